//! The multi-view benchmark of Strecha et al. (CVPR 2008: fountain-P11, castle-P30, ...) in
//! its native layout: `images/NNNN.jpg` and one `gt_dense_cameras/NNNN.jpg.camera` per image.
//!
//! A camera file holds 26 whitespace-separated numbers: K (3 rows), three radial distortion
//! coefficients, R (3 rows, **camera-to-world**), the camera centre C (3 numbers), then the
//! `width height` K is for. A world point X projects to `x ~ K R^T (X - C)`, so the project's
//! world-to-camera pose is `R_wc = R^T`, `t_wc = -R^T C` (the axes are OpenCV's already).
//! relpose models undistorted pinhole cameras: nonzero distortion is an error. The layout has
//! no depth range; pairs use the cameras' common focus.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{
    DatasetError, Scene, View, as_count, fit_to_image, image_size_of, numbered_lines, parse_numbers,
};
use crate::camera::{Camera, ImageSize};
use crate::pose::{Pose, rotation_from_matrix};

/// The folder of the camera files.
pub const CAMERA_DIR: &str = "gt_dense_cameras";

/// The suffix of a camera file (after the image's file name).
pub const CAMERA_SUFFIX: &str = ".camera";

/// The numbers of a camera file: K 9, distortion 3, R 9, C 3, width and height 2.
const NUMBERS: usize = 26;

/// Whether a folder has the Strecha layout (a `gt_dense_cameras/` folder).
pub fn looks_like_scene(dir: &Path) -> bool {
    dir.join(CAMERA_DIR).is_dir()
}

/// Reads one `.camera` file: the camera (world to camera) and the image size K is for.
pub fn read_camera(path: &Path) -> Result<(Camera, ImageSize), DatasetError> {
    parse_camera(path, &super::read_camera_text(path)?)
}

/// Parses the text of a `.camera` file; `path` names it in errors.
pub fn parse_camera(path: &Path, text: &str) -> Result<(Camera, ImageSize), DatasetError> {
    // Each number with the line it is on, so that errors can name the line.
    let mut values: Vec<(usize, f64)> = Vec::with_capacity(NUMBERS);
    let mut last_line = 0;
    for (line_no, line) in numbered_lines(text) {
        let numbers = parse_numbers(path, line_no, line)?;
        if values.len() + numbers.len() > NUMBERS {
            return Err(DatasetError::parse(
                path,
                line_no,
                format!("has more than the {NUMBERS} numbers of a camera file {}", LAYOUT_HINT),
            ));
        }
        values.extend(numbers.into_iter().map(|v| (line_no, v)));
        last_line = line_no;
    }
    if values.len() != NUMBERS {
        return Err(DatasetError::parse(
            path,
            last_line,
            format!("has {} numbers, expected {NUMBERS} {}", values.len(), LAYOUT_HINT),
        ));
    }
    let v: Vec<f64> = values.iter().map(|(_, v)| *v).collect();
    let line = |i: usize| values[i].0;
    let k = Matrix3::from_row_slice(&v[0..9]);
    let distortion = &v[9..12];
    if distortion.iter().any(|d| *d != 0.0) {
        return Err(DatasetError::parse(
            path,
            line(9),
            format!(
                "distortion coefficients {distortion:?} are not zero; relpose models undistorted \
                 pinhole cameras, so undistort the images (and zero the coefficients) first"
            ),
        ));
    }
    let r_cw = Matrix3::from_row_slice(&v[12..21]);
    let rotation =
        rotation_from_matrix(&r_cw).map_err(|e| DatasetError::camera(path, line(12), e))?;
    let center = Vector3::new(v[21], v[22], v[23]);
    let r_wc = rotation.inverse().into_inner();
    let pose = Pose::from_rt(&r_wc, &(-(r_wc * center)))
        .map_err(|e| DatasetError::camera(path, line(21), e))?;
    let camera = Camera::new(k, pose).map_err(|e| DatasetError::camera(path, line(0), e))?;
    let size = |i: usize, what: &str| -> Result<u32, DatasetError> {
        let n = as_count(path, line(i), v[i], u32::MAX as usize, what)?;
        if n == 0 {
            return Err(DatasetError::parse(path, line(i), format!("{what} is 0")));
        }
        Ok(n as u32)
    };
    let image_size = ImageSize::new(size(24, "width")?, size(25, "height")?);
    Ok((camera, image_size))
}

const LAYOUT_HINT: &str =
    "(K 3x3, 3 distortion coefficients, R 3x3 camera-to-world, centre C, width height)";

/// The image a camera file is for: `images/NAME` (or `NAME` beside the scene folder's files)
/// for `gt_dense_cameras/NAME.camera`.
fn image_for(dir: &Path, name: &str) -> Option<PathBuf> {
    [dir.join("images").join(name), dir.join(name)].into_iter().find(|p| p.is_file())
}

/// Loads a Strecha scene folder. Cameras are rescaled when an image is not the size its
/// camera file gives (a downscaled copy); a different aspect ratio is an error.
pub fn load(dir: &Path) -> Result<Scene, DatasetError> {
    let cams = dir.join(CAMERA_DIR);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&cams)
        .map_err(|e| DatasetError::io(&cams, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.to_string_lossy().ends_with(CAMERA_SUFFIX))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(DatasetError::Missing {
            message: format!("{} has no *{CAMERA_SUFFIX} files", cams.display()),
        });
    }
    let mut views = Vec::with_capacity(files.len());
    for file in files {
        let name = file.file_name().map_or_else(String::new, |n| {
            n.to_string_lossy().trim_end_matches(CAMERA_SUFFIX).to_string()
        });
        let (camera, calibrated) = read_camera(&file)?;
        let image = image_for(dir, &name).ok_or_else(|| DatasetError::Missing {
            message: format!(
                "no image {} for camera {}",
                dir.join("images").join(&name).display(),
                file.display()
            ),
        })?;
        let actual = image_size_of(&image)?;
        check_aspect(&file, calibrated, actual, &image)?;
        let id = Path::new(&name)
            .file_stem()
            .map_or_else(|| name.clone(), |s| s.to_string_lossy().into_owned());
        views.push(View {
            id,
            image: Some(image),
            camera: fit_to_image(camera, calibrated, actual),
            image_size: actual,
            depth_range: None,
            distortion: None,
        });
    }
    let name =
        dir.file_name().map_or_else(|| "strecha".to_string(), |n| n.to_string_lossy().into_owned());
    Ok(Scene { name, views })
}

/// An image may be a resized copy of the one a camera is for, but not a crop or another image.
pub(super) fn check_aspect(
    camera_file: &Path,
    calibrated: ImageSize,
    actual: ImageSize,
    image: &Path,
) -> Result<(), DatasetError> {
    let sx = f64::from(actual.width) / f64::from(calibrated.width);
    let sy = f64::from(actual.height) / f64::from(calibrated.height);
    // One pixel of rounding on either side of the resized image.
    let tolerance = 1.0 / f64::from(actual.width.min(actual.height)) + 1e-12;
    if ((sx - sy) / sx.max(sy)).abs() > tolerance {
        return Err(DatasetError::parse(
            camera_file,
            0,
            format!(
                "is for {calibrated} images but {} is {actual}, another aspect ratio",
                image.display()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::test_util::{shared_data, test_data};
    use approx::assert_relative_eq;

    /// fountain-P11's 0000.jpg.camera, verbatim.
    const FOUNTAIN_0000: &str = "1379.74 0 760.345 \n0 1382.08 503.405 \n0 0 1 \n0 0 0\n\
        0.450927 -0.0945642 -0.887537 \n-0.892535 -0.0401974 -0.449183 \n\
        0.00679989 0.994707 -0.102528 \n-7.28137 -7.57667 0.204446 \n1536 1024\n";

    #[test]
    fn camera_file_converts_to_world_to_camera() {
        let (cam, size) = parse_camera(Path::new("0000.jpg.camera"), FOUNTAIN_0000).unwrap();
        assert_eq!(size, ImageSize::new(1536, 1024));
        assert_relative_eq!(cam.k[(0, 0)], 1379.74);
        assert_relative_eq!(cam.k[(1, 2)], 503.405);
        // The centre is C, and x ~ K R^T (X - C) with R the file's camera-to-world matrix.
        let c = Vector3::new(-7.28137, -7.57667, 0.204446);
        assert_relative_eq!(cam.center(), c, epsilon = 1e-5);
        let r_cw = Matrix3::new(
            0.450927, -0.0945642, -0.887537, -0.892535, -0.0401974, -0.449183, 0.00679989,
            0.994707, -0.102528,
        );
        // A point 5 m in front of the camera (camera coordinates mapped to the world by R, C).
        let x = c + r_cw * Vector3::new(0.3, -0.2, 5.0);
        let expected = cam.k * (r_cw.transpose() * (x - c));
        let got = cam.project(&x).unwrap();
        assert_relative_eq!(got.x, expected.x / expected.z, epsilon = 1e-3);
        assert_relative_eq!(got.y, expected.y / expected.z, epsilon = 1e-3);
        // The optical axis is R's third column (camera z in world coordinates).
        let axis = cam.optical_axis();
        assert!((axis - r_cw.column(2)).norm() < 1e-5, "{axis}");
    }

    #[test]
    fn bad_camera_files_name_the_file_line_and_value() {
        let p = Path::new("x.jpg.camera");
        let err = |text: &str| parse_camera(p, text).unwrap_err().to_string();
        let lines: Vec<&str> = FOUNTAIN_0000.lines().collect();
        let with = |i: usize, line: &str| {
            let mut l = lines.clone();
            l[i] = line;
            l.join("\n")
        };
        // Too few and too many numbers.
        let msg = err(&lines[..8].join("\n"));
        assert!(msg.contains("x.jpg.camera:8") && msg.contains("24 numbers, expected 26"), "{msg}");
        let msg = err(&(FOUNTAIN_0000.to_string() + "7\n"));
        assert!(msg.contains("x.jpg.camera:10") && msg.contains("more than the 26"), "{msg}");
        // A non-number and a non-finite number.
        let msg = err(&with(7, "-7.28137 x 0.204446"));
        assert!(msg.contains(":8") && msg.contains("'x'"), "{msg}");
        let msg = err(&with(7, "-7.28137 inf 0.204446"));
        assert!(msg.contains(":8") && msg.contains("not a finite number"), "{msg}");
        // Distortion is rejected, not ignored.
        let msg = err(&with(3, "0.01 0 0"));
        assert!(msg.contains(":4") && msg.contains("distortion") && msg.contains("0.01"), "{msg}");
        // R must be a rotation (a reflection is not).
        let msg = err(&with(6, "-0.00679989 -0.994707 0.102528"));
        assert!(msg.contains(":5") && msg.contains("not a rotation"), "{msg}");
        // K must be an intrinsic matrix, the size positive integers.
        let msg = err(&with(0, "-1379.74 0 760.345"));
        assert!(msg.contains(":1") && msg.contains("focal"), "{msg}");
        let msg = err(&with(8, "1536.5 1024"));
        assert!(msg.contains(":9") && msg.contains("width 1536.5"), "{msg}");
        let msg = err(&with(8, "1536 0"));
        assert!(msg.contains(":9") && msg.contains("height is 0"), "{msg}");
        let missing = read_camera(Path::new("/nonexistent/0.jpg.camera")).unwrap_err();
        assert!(missing.to_string().contains("/nonexistent/0.jpg.camera"), "{missing}");
    }

    #[test]
    fn folder_problems_are_reported() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join(CAMERA_DIR)).unwrap();
        assert!(load(d.path()).unwrap_err().to_string().contains("no *.camera files"));
        std::fs::write(d.path().join(CAMERA_DIR).join("0000.jpg.camera"), FOUNTAIN_0000).unwrap();
        let msg = load(d.path()).unwrap_err().to_string();
        assert!(msg.contains("no image") && msg.contains("0000.jpg"), "{msg}");
        // A crop (another aspect ratio) is not the image the camera is for.
        std::fs::create_dir_all(d.path().join("images")).unwrap();
        image::RgbImage::new(300, 256).save(d.path().join("images/0000.jpg")).unwrap();
        let msg = load(d.path()).unwrap_err().to_string();
        assert!(msg.contains("another aspect ratio") && msg.contains("300x256"), "{msg}");
        assert_eq!(crate::datasets::detect(d.path()).unwrap(), crate::datasets::Layout::Strecha);
    }

    #[test]
    fn fixture_loads_with_rescaled_cameras() {
        // Three fountain-P11 views, images downscaled 4x to 384x256 (camera files verbatim).
        let scene = crate::datasets::load(&test_data().join("strecha_mini")).unwrap();
        assert_eq!(scene.name, "strecha_mini");
        assert_eq!(
            scene.views.iter().map(|v| v.id.as_str()).collect::<Vec<_>>(),
            ["0000", "0001", "0002"]
        );
        let v = &scene.views[0];
        assert_eq!(v.image_size, ImageSize::new(384, 256));
        assert_relative_eq!(v.camera.k[(0, 0)], 1379.74 / 4.0, epsilon = 1e-9);
        assert_relative_eq!(v.camera.k[(0, 2)], (760.345 + 0.5) / 4.0 - 0.5, epsilon = 1e-9);
        // The frusta overlap (the cameras face the fountain), with no depth range given.
        let pairs = crate::pairs::generate(&scene, &crate::pairs::PairOptions::default()).unwrap();
        assert_eq!(pairs.pairs.len(), 3, "{:?}", pairs.pairs);
    }

    #[test]
    fn real_scenes_load() {
        let Some(root) = shared_data("strecha") else { return };
        for (scene, n) in [("fountain-P11", 11), ("castle-P30", 30)] {
            let s = load(&root.join(scene)).unwrap();
            assert_eq!(s.views.len(), n);
            assert!(s.views.iter().all(|v| v.image_size == ImageSize::new(1536, 1024)));
            let pairs = crate::pairs::generate(&s, &crate::pairs::PairOptions::default()).unwrap();
            assert!(pairs.pairs.len() >= n - 1, "{scene}: {} pairs", pairs.pairs.len());
            assert!(pairs.no_baseline.is_empty());
        }
    }
}
