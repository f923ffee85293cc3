//! The MVSNet layout: `cams/XXXXXXXX_cam.txt`, `images/XXXXXXXX.{jpg,png}`, `pair.txt`.
//!
//! A camera file holds `extrinsic` and a 4x4 world-to-camera matrix, `intrinsic` and a 3x3 K,
//! then one line of depth values: `min interval` (MVSNet's DTU files; 192 planes assumed when
//! the second value is smaller than the first), `min max` (when it is larger),
//! `min interval num` or `min interval num max`.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4};

use super::{DatasetError, Scene, View, image_size_of, numbered_lines, parse_numbers, read_text};
use crate::camera::Camera;
use crate::frustum::DepthRange;
use crate::pose::Pose;

/// Planes assumed when a camera file gives only `min interval`.
pub const DEFAULT_DEPTH_PLANES: f64 = 192.0;

/// One camera file: the camera and its depth range.
pub fn read_cam(path: &Path) -> Result<(Camera, Option<DepthRange>), DatasetError> {
    let text = super::read_camera_text(path)?;
    let lines: Vec<(usize, &str)> = numbered_lines(&text).collect();
    let find = |key: &str| {
        lines
            .iter()
            .position(|(_, l)| l.eq_ignore_ascii_case(key))
            .ok_or_else(|| DatasetError::parse(path, 0, format!("has no '{key}' line")))
    };
    let rows = |start: usize, n: usize, width: usize| -> Result<Vec<f64>, DatasetError> {
        let mut out = Vec::with_capacity(n * width);
        for i in 0..n {
            let (no, line) = *lines.get(start + i).ok_or_else(|| {
                DatasetError::parse(path, lines.last().map_or(0, |l| l.0), "ends too early")
            })?;
            let v = parse_numbers(path, no, line)?;
            if v.len() != width {
                return Err(DatasetError::parse(
                    path,
                    no,
                    format!("has {} numbers, expected {width}", v.len()),
                ));
            }
            out.extend(v);
        }
        Ok(out)
    };
    let e = find("extrinsic")?;
    let ext = Matrix4::from_row_slice(&rows(e + 1, 4, 4)?);
    let i = find("intrinsic")?;
    let k = Matrix3::from_row_slice(&rows(i + 1, 3, 3)?);
    let line_of = lines[e].0;
    let pose = Pose::from_matrix4(&ext).map_err(|err| DatasetError::camera(path, line_of, err))?;
    let camera = Camera::new(k, pose).map_err(|err| DatasetError::camera(path, lines[i].0, err))?;
    let depth = match lines.get(i + 4) {
        None => None,
        Some(&(no, line)) => {
            let v = parse_numbers(path, no, line)?;
            let range = match v.as_slice() {
                [min, b] if b > min => DepthRange { near: *min, far: *b },
                [min, interval] => {
                    DepthRange { near: *min, far: min + interval * (DEFAULT_DEPTH_PLANES - 1.0) }
                }
                [min, interval, num] => {
                    DepthRange { near: *min, far: min + interval * (num - 1.0) }
                }
                [min, _, _, max] => DepthRange { near: *min, far: *max },
                _ => {
                    return Err(DatasetError::parse(
                        path,
                        no,
                        format!("has {} depth values, expected 2 to 4", v.len()),
                    ));
                }
            };
            if let Err(reason) = range.check() {
                return Err(DatasetError::parse(
                    path,
                    no,
                    format!("depth range {:?} .. {:?}: {reason}", range.near, range.far),
                ));
            }
            Some(range)
        }
    };
    Ok((camera, depth))
}

/// The image of view `id`: `images/ID.jpg`, `.png` or `.jpeg`.
fn image_for(dir: &Path, id: &str) -> Option<PathBuf> {
    ["jpg", "png", "jpeg", "JPG", "PNG"]
        .iter()
        .map(|ext| dir.join("images").join(format!("{id}.{ext}")))
        .find(|p| p.is_file())
}

/// One entry of `pair.txt`: a reference view and its (neighbour, score) list.
pub type PairFileEntry = (usize, Vec<(usize, f64)>);

/// MVSNet's `pair.txt`: for each view, its neighbours with scores.
pub fn read_pair_file(path: &Path) -> Result<Vec<PairFileEntry>, DatasetError> {
    let text = read_text(path)?;
    let mut lines = numbered_lines(&text);
    let (first_no, first) = lines.next().ok_or_else(|| DatasetError::parse(path, 0, "is empty"))?;
    let count: usize = first
        .parse()
        .map_err(|_| DatasetError::parse(path, first_no, format!("'{first}' is not a count")))?;
    // Nothing is sized by the count: it is checked against the entries that follow.
    let mut out = Vec::new();
    while let Some((no, ref_line)) = lines.next() {
        let reference = super::parse_count(path, no, ref_line)?;
        let (no, line) = lines
            .next()
            .ok_or_else(|| DatasetError::parse(path, no, "ends before the neighbour list"))?;
        let tokens: Vec<&str> = line.split_whitespace().collect();
        let n = super::parse_count(path, no, tokens.first().copied().unwrap_or(""))?;
        if Some(tokens.len()) != n.checked_mul(2).and_then(|m| m.checked_add(1)) {
            return Err(DatasetError::parse(
                path,
                no,
                format!("announces {n} neighbours but has {} numbers", tokens.len()),
            ));
        }
        let neighbours = tokens[1..]
            .chunks(2)
            .map(|c| {
                let id = super::parse_count(path, no, c[0])?;
                let score = parse_numbers(path, no, c[1])?[0];
                Ok((id, score))
            })
            .collect::<Result<Vec<_>, DatasetError>>()?;
        out.push((reference, neighbours));
    }
    if out.len() != count {
        return Err(DatasetError::parse(
            path,
            first_no,
            format!("announces {count} views but lists {}", out.len()),
        ));
    }
    Ok(out)
}

/// Loads an MVSNet scan folder. The layout does not record the size a camera file was made
/// for, so each camera is taken as made for the image beside it (as in MVSNet's test sets).
pub fn load(dir: &Path) -> Result<Scene, DatasetError> {
    let cams = dir.join("cams");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&cams)
        .map_err(|e| DatasetError::io(&cams, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with("_cam.txt"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(DatasetError::Missing {
            message: format!("{} has no *_cam.txt files", cams.display()),
        });
    }
    let mut views = Vec::with_capacity(files.len());
    for f in files {
        let id = f.file_name().map_or_else(String::new, |n| {
            n.to_string_lossy().trim_end_matches("_cam.txt").to_string()
        });
        let (camera, depth_range) = read_cam(&f)?;
        let image = image_for(dir, &id).ok_or_else(|| DatasetError::Missing {
            message: format!(
                "no image for camera {} in {}",
                f.display(),
                dir.join("images").display()
            ),
        })?;
        let image_size = image_size_of(&image)?;
        views.push(View {
            id,
            image: Some(image),
            camera,
            image_size,
            depth_range,
            distortion: None,
        });
    }
    let pair_file = dir.join("pair.txt");
    if pair_file.is_file() {
        // Validate it: a broken pair.txt is reported, not ignored.
        for (reference, neighbours) in read_pair_file(&pair_file)? {
            if let Some(bad) = std::iter::once(reference)
                .chain(neighbours.iter().map(|n| n.0))
                .find(|&i| i >= views.len())
            {
                return Err(DatasetError::parse(
                    &pair_file,
                    0,
                    format!("names view {bad}, but there are {} cameras", views.len()),
                ));
            }
        }
    }
    let name =
        dir.file_name().map_or_else(|| "mvsnet".to_string(), |n| n.to_string_lossy().into_owned());
    Ok(Scene { name, views })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_cam(dir: &Path, id: &str, depth: &str) {
        let text = format!(
            "extrinsic\n1 0 0 0\n0 1 0 0\n0 0 1 {}\n0 0 0 1\n\nintrinsic\n100 0 32\n0 100 24\n0 0 1\n\n{depth}\n",
            id.len()
        );
        std::fs::write(dir.join("cams").join(format!("{id}_cam.txt")), text).unwrap();
    }

    fn write_image(dir: &Path, id: &str) {
        image::RgbImage::new(64, 48).save(dir.join("images").join(format!("{id}.png"))).unwrap();
    }

    #[test]
    fn loads_cameras_depths_and_pairs() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("cams")).unwrap();
        std::fs::create_dir_all(d.path().join("images")).unwrap();
        write_cam(d.path(), "00000000", "425 2.5");
        write_cam(d.path(), "00000001", "1.0 3.0");
        write_image(d.path(), "00000000");
        write_image(d.path(), "00000001");
        std::fs::write(d.path().join("pair.txt"), "2\n0\n1 1 10.0\n1\n1 0 10.0\n").unwrap();
        let scene = load(d.path()).unwrap();
        assert_eq!(scene.views.len(), 2);
        assert_eq!(
            scene.views[0].depth_range,
            Some(DepthRange { near: 425.0, far: 425.0 + 2.5 * 191.0 })
        );
        assert_eq!(scene.views[1].depth_range, Some(DepthRange { near: 1.0, far: 3.0 }));
        assert_eq!(scene.views[0].image_size, crate::ImageSize::new(64, 48));
        std::fs::write(d.path().join("pair.txt"), "2\n0\n1 5 10.0\n1\n1 0 10.0\n").unwrap();
        assert!(load(d.path()).unwrap_err().to_string().contains("names view 5"));
        std::fs::write(d.path().join("pair.txt"), "2\n0\n2 1 10.0\n1\n1 0 10.0\n").unwrap();
        assert!(load(d.path()).unwrap_err().to_string().contains("announces 2 neighbours"));
    }

    #[test]
    fn pair_file_counts_are_checked_against_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pair.txt");
        let err = |text: &str| {
            std::fs::write(&p, text).unwrap();
            read_pair_file(&p).unwrap_err().to_string()
        };
        // A count of 1e15 used to size an allocation and abort the process.
        let msg = err("1000000000000000\n0\n1 1 10.0\n");
        assert!(
            msg.contains("pair.txt:1")
                && msg.contains("announces 1000000000000000 views but lists 1"),
            "{msg}"
        );
        // Neighbour counts whose 2n + 1 overflows, negative and fractional ids.
        let msg = err("1\n0\n18446744073709551615 1 10.0\n");
        assert!(
            msg.contains("pair.txt:3") && msg.contains("announces 18446744073709551615 neighbours"),
            "{msg}"
        );
        let msg = err("1\n0\n1e300 1 10.0\n");
        assert!(msg.contains("pair.txt:3") && msg.contains("'1e300'"), "{msg}");
        let msg = err("1\n-1\n1 1 10.0\n");
        assert!(msg.contains("pair.txt:2") && msg.contains("'-1'"), "{msg}");
        let msg = err("1\n0\n1 1.5 10.0\n");
        assert!(msg.contains("pair.txt:3") && msg.contains("'1.5'"), "{msg}");
        let msg = err("1\n0\n1 1 nan\n");
        assert!(msg.contains("pair.txt:3") && msg.contains("not a finite number"), "{msg}");
        std::fs::write(&p, "2\n0\n1 1 10.0\n1\n1 0 9.5\n").unwrap();
        assert_eq!(read_pair_file(&p).unwrap(), vec![(0, vec![(1, 10.0)]), (1, vec![(0, 9.5)])]);
    }

    #[test]
    fn unusable_depth_ranges_are_reported() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("cams")).unwrap();
        for (depth, why) in [
            ("425 1e300 192", "outside"),
            ("-1 2.5", "0 < near < far"),
            ("1 -0.5", "0 < near < far"),
            ("1e-12 1", "outside"),
        ] {
            write_cam(d.path(), "00000000", depth);
            let msg = read_cam(&d.path().join("cams/00000000_cam.txt")).unwrap_err().to_string();
            assert!(msg.contains("_cam.txt:12") && msg.contains(why), "{depth}: {msg}");
        }
    }

    #[test]
    fn bad_camera_files_are_reported() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x_cam.txt");
        std::fs::write(
            &p,
            "extrinsic\n1 0 0 0\n0 1 0\n0 0 1 0\n0 0 0 1\nintrinsic\n1 0 0\n0 1 0\n0 0 1\n",
        )
        .unwrap();
        let msg = read_cam(&p).unwrap_err().to_string();
        assert!(msg.contains("x_cam.txt:3") && msg.contains("3 numbers, expected 4"), "{msg}");
        std::fs::write(&p, "intrinsic\n1 0 0\n0 1 0\n0 0 1\n").unwrap();
        assert!(read_cam(&p).unwrap_err().to_string().contains("no 'extrinsic' line"));
    }
}
