//! Middlebury multi-view `*_par.txt` files.
//!
//! Line 1 is the number of images; then one line per image:
//! `name k11 .. k33 r11 .. r33 t1 t2 t3`, projection `K [R t]` (world -> camera, OpenCV axes,
//! origin top-left), already in the project convention. Images are looked up beside the file,
//! then in an `images/` folder beside it.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{DatasetError, Scene, View, image_size_of, numbered_lines, parse_numbers, read_text};
use crate::camera::Camera;
use crate::pose::Pose;

/// The first `*_par.txt` file in a folder (sorted by name), if any.
pub fn find_par_file(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.to_string_lossy().ends_with("_par.txt"))
        .collect();
    found.sort();
    found.into_iter().next()
}

/// Loads a `*_par.txt` file; images are looked up beside it (their sizes are read from them).
pub fn load(par_file: &Path) -> Result<Scene, DatasetError> {
    let text = read_text(par_file)?;
    let mut lines = numbered_lines(&text);
    let (first_no, first) = lines.next().ok_or_else(|| {
        DatasetError::parse(par_file, 0, "is empty, expected the number of images on line 1")
    })?;
    let count: usize = first.parse().map_err(|_| {
        DatasetError::parse(par_file, first_no, format!("'{first}' is not an image count"))
    })?;
    // The count is checked against the file before anything is sized by it.
    let camera_lines: Vec<(usize, &str)> = lines.collect();
    if camera_lines.len() != count {
        return Err(DatasetError::parse(
            par_file,
            first_no,
            format!("announces {count} images but {} lines follow", camera_lines.len()),
        ));
    }
    let dir = par_file.parent().unwrap_or(Path::new("."));
    let mut views = Vec::with_capacity(camera_lines.len());
    for (line_no, line) in camera_lines {
        let (name, rest) = line
            .split_once(char::is_whitespace)
            .ok_or_else(|| DatasetError::parse(par_file, line_no, "has a name but no numbers"))?;
        let v = parse_numbers(par_file, line_no, rest)?;
        if v.len() != 21 {
            return Err(DatasetError::parse(
                par_file,
                line_no,
                format!("has {} numbers after the name, expected 21 (K, R, t)", v.len()),
            ));
        }
        let k = Matrix3::from_row_slice(&v[0..9]);
        let r = Matrix3::from_row_slice(&v[9..18]);
        let t = Vector3::new(v[18], v[19], v[20]);
        let pose = Pose::from_rt(&r, &t).map_err(|e| DatasetError::camera(par_file, line_no, e))?;
        let camera =
            Camera::new(k, pose).map_err(|e| DatasetError::camera(par_file, line_no, e))?;
        let image = [dir.join(name), dir.join("images").join(name)]
            .into_iter()
            .find(|p| p.is_file())
            .unwrap_or_else(|| dir.join(name));
        let image_size = image_size_of(&image)?;
        let id = Path::new(name)
            .file_stem()
            .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned());
        views.push(View {
            id,
            image: Some(image),
            camera,
            image_size,
            depth_range: None,
            distortion: None,
        });
    }
    let name = par_file
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().trim_end_matches("_par.txt").to_string());
    Ok(Scene { name, views })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::test_util::test_data;

    #[test]
    fn dino_ring_loads() {
        let scene = load(&test_data().join("dino_sparse_ring/dinoSR_par.txt")).unwrap();
        assert_eq!(scene.views.len(), 16);
        assert_eq!(scene.name, "dinoSR");
        assert_eq!(scene.views[0].image_size, crate::ImageSize::new(640, 480));
        assert!((scene.views[0].camera.k[(0, 0)] - 3310.4).abs() < 1e-9);
    }

    #[test]
    fn scan24_cameras_match_the_dtu_rig() {
        // Image k of the 384x384 copy is DTU position k+1, cropped and resized.
        let scene = load(&test_data().join("dtu_scan24_384/scan24_par.txt")).unwrap();
        assert_eq!(scene.views.len(), 49);
        let rig =
            crate::datasets::dtu::load_rig(&test_data().join("dtu_calibration/cal18"), 49).unwrap();
        for (a, b) in scene.views.iter().zip(&rig.views) {
            let d = (a.camera.center() - b.camera.center()).norm();
            assert!(d < 1e-3 * b.camera.center().norm().max(1.0), "centre differs by {d}");
        }
    }

    #[test]
    fn malformed_files_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x_par.txt");
        std::fs::write(&p, "1\na.png 1 0 0 0 1 0 0 0 1 1 0 0 0 1 0 0 0 1 0 0\n").unwrap();
        let msg = load(&p).unwrap_err().to_string();
        assert!(msg.contains("x_par.txt:2") && msg.contains("20 numbers"), "{msg}");
        std::fs::write(&p, "").unwrap();
        assert!(load(&p).unwrap_err().to_string().contains("empty"));
        std::fs::write(&p, "two\n").unwrap();
        assert!(load(&p).unwrap_err().to_string().contains("'two'"));
        std::fs::write(&p, "1\na.png 1 0 0 0 1 0 0 0 1 1 0 0 0 1 0 0 0 -1 0 0 0\n").unwrap();
        assert!(load(&p).unwrap_err().to_string().contains("not a rotation"));
    }

    #[test]
    fn image_counts_are_checked_against_the_file() {
        // A count of 1e15 used to size an allocation and abort the process.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x_par.txt");
        let line = "a.png 1 0 0 0 1 0 0 0 1 1 0 0 0 1 0 0 0 1 0 0 0\n";
        for (count, follow) in [("1000000000000000", 1), ("18446744073709551615", 1), ("2", 1)] {
            std::fs::write(&p, format!("{count}\n{line}")).unwrap();
            let msg = load(&p).unwrap_err().to_string();
            assert!(
                msg.contains("x_par.txt:1")
                    && msg.contains(&format!("announces {count} images but {follow} lines")),
                "{msg}"
            );
        }
        for bad in ["-1", "1e15", "99999999999999999999999"] {
            std::fs::write(&p, format!("{bad}\n{line}")).unwrap();
            let msg = load(&p).unwrap_err().to_string();
            assert!(msg.contains("is not an image count"), "{bad}: {msg}");
        }
    }
}
