//! Bundler v0.3 and 1DSfM: `list.txt` + `gt_bundle.out` (or `bundle.out`).
//!
//! Bundler cameras look down -Z with y up: `x_b = R X + t` with image coordinates
//! `(-f x_b/z_b, -f y_b/z_b)` measured from the image centre with y up. The project convention
//! (x right, y down, z forward) is `x_cam = D x_b` with `D = diag(1, -1, -1)`, so
//! `R' = D R`, `t' = D t`; K has focal f and the principal point at the image centre.
//! Cameras that were not reconstructed (all zeros) are skipped. Radial distortion (k1, k2) is
//! ignored. Each camera's depth range is taken from the 3D points it sees.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::{DatasetError, Scene, View, as_count, image_size_of, parse_numbers, read_text};
use crate::camera::Camera;
use crate::frustum::DepthRange;
use crate::pose::Pose;

/// Margin applied to the 2nd-98th percentile depths of a camera's points.
const DEPTH_MARGIN: f64 = 0.2;

struct BundleCamera {
    focal: f64,
    pose: Option<Pose>,
    line: usize,
}

/// The bundle file of a folder: `gt_bundle.out`, else `bundle.out`, else `bundle/bundle.out`.
pub fn find_bundle(dir: &Path) -> Option<PathBuf> {
    ["gt_bundle.out", "bundle.out", "bundle/bundle.out"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.is_file())
}

/// Loads a Bundler / 1DSfM folder.
pub fn load(dir: &Path) -> Result<Scene, DatasetError> {
    let list_path = dir.join("list.txt");
    let list_text = read_text(&list_path)?;
    let images: Vec<(usize, String)> = list_text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| l.split_whitespace().next().map(|name| (i + 1, name.to_string())))
        .collect();
    if images.is_empty() {
        return Err(DatasetError::parse(&list_path, 0, "lists no images"));
    }
    let bundle_path = find_bundle(dir).ok_or_else(|| DatasetError::Missing {
        message: format!("{} has list.txt but no gt_bundle.out or bundle.out", dir.display()),
    })?;
    let text = read_text(&bundle_path)?;
    // Tokenise by line so that errors can name a line.
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let mut next_row = |n: usize, what: &str| -> Result<(usize, Vec<f64>), DatasetError> {
        let (no, line) = rows.next().ok_or_else(|| {
            DatasetError::parse(&bundle_path, 0, format!("ends early, expected {what}"))
        })?;
        let v = parse_numbers(&bundle_path, no, line)?;
        if n != 0 && v.len() != n {
            return Err(DatasetError::parse(
                &bundle_path,
                no,
                format!("has {} numbers, expected {n} ({what})", v.len()),
            ));
        }
        Ok((no, v))
    };
    let (header_line, header) = next_row(2, "camera and point counts")?;
    let n_cams = as_count(&bundle_path, header_line, header[0], images.len(), "camera count")
        .map_err(|_| {
            DatasetError::parse(
                &bundle_path,
                header_line,
                format!(
                    "has {} cameras but {} lists {} images",
                    header[0],
                    list_path.display(),
                    images.len()
                ),
            )
        })?;
    // Points are read one by one until the file ends: the count sizes nothing.
    let n_points = as_count(&bundle_path, header_line, header[1], usize::MAX, "point count")?;
    if n_cams != images.len() {
        return Err(DatasetError::parse(
            &bundle_path,
            header_line,
            format!(
                "has {n_cams} cameras but {} lists {} images",
                list_path.display(),
                images.len()
            ),
        ));
    }
    let mut cams = Vec::with_capacity(n_cams);
    for _ in 0..n_cams {
        let (line, fk) = next_row(3, "f k1 k2")?;
        let mut r = Vec::with_capacity(9);
        for _ in 0..3 {
            r.extend(next_row(3, "a rotation row")?.1);
        }
        let (_, t) = next_row(3, "a translation")?;
        let all_zero = fk[0] == 0.0 && r.iter().chain(t.iter()).all(|v| *v == 0.0);
        let pose = if all_zero {
            None
        } else {
            let d = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
            let r_b = Matrix3::from_row_slice(&r);
            let t_b = Vector3::new(t[0], t[1], t[2]);
            Some(
                Pose::from_rt(&(d * r_b), &(d * t_b))
                    .map_err(|e| DatasetError::camera(&bundle_path, line, e))?,
            )
        };
        cams.push(BundleCamera { focal: fk[0], pose, line });
    }
    // Points: position, colour, view list. Collect each camera's point depths.
    let mut depths: Vec<Vec<f64>> = vec![Vec::new(); n_cams];
    for _ in 0..n_points {
        let (_, x) = next_row(3, "a point position")?;
        next_row(3, "a point colour")?;
        let (no, views) = next_row(0, "a point's view list")?;
        let n = as_count(
            &bundle_path,
            no,
            views.first().copied().unwrap_or(-1.0),
            views.len(),
            "view count",
        )?;
        if views.len() != 1 + 4 * n {
            return Err(DatasetError::parse(
                &bundle_path,
                no,
                format!("view list announces {n} views but has {} numbers", views.len()),
            ));
        }
        let xw = Vector3::new(x[0], x[1], x[2]);
        for v in views[1..].chunks(4) {
            let cam = as_count(&bundle_path, no, v[0], usize::MAX, "camera index")?;
            if let Some(pose) = cams.get(cam).and_then(|c| c.pose.as_ref()) {
                let z = pose.apply(&xw).z;
                if z > 0.0 {
                    depths[cam].push(z);
                }
            } else if cam >= n_cams {
                return Err(DatasetError::parse(
                    &bundle_path,
                    no,
                    format!("names camera {cam} of {n_cams}"),
                ));
            }
        }
    }
    let mut views = Vec::new();
    for (i, ((list_line, name), cam)) in images.iter().zip(&cams).enumerate() {
        let Some(pose) = cam.pose else { continue };
        if !(cam.focal > 0.0) {
            return Err(DatasetError::parse(
                &bundle_path,
                cam.line,
                format!("camera {i} has focal {}", cam.focal),
            ));
        }
        let image = dir.join(name);
        let image_size = image_size_of(&image).map_err(|e| match e {
            DatasetError::Image { message, .. } => DatasetError::parse(
                &list_path,
                *list_line,
                format!(
                    "image {} cannot be read ({message}); Bundler needs it for the principal point",
                    image.display()
                ),
            ),
            other => other,
        })?;
        let cx = f64::from(image_size.width) / 2.0 - 0.5;
        let cy = f64::from(image_size.height) / 2.0 - 0.5;
        let k = Matrix3::new(cam.focal, 0.0, cx, 0.0, cam.focal, cy, 0.0, 0.0, 1.0);
        let camera =
            Camera::new(k, pose).map_err(|e| DatasetError::camera(&bundle_path, cam.line, e))?;
        let depth_range = depth_range_of(&mut depths[i]);
        let id = Path::new(name)
            .file_stem()
            .map_or_else(|| name.clone(), |s| s.to_string_lossy().into_owned());
        views.push(View {
            id,
            image: Some(image),
            camera,
            image_size,
            depth_range,
            distortion: None,
        });
    }
    if views.is_empty() {
        return Err(DatasetError::parse(&bundle_path, header_line, "has no reconstructed camera"));
    }
    let name =
        dir.file_name().map_or_else(|| "bundler".to_string(), |n| n.to_string_lossy().into_owned());
    Ok(Scene { name, views })
}

/// Robust depth range of a camera's points (2nd-98th percentile with a margin).
pub(super) fn depth_range_of(depths: &mut [f64]) -> Option<DepthRange> {
    if depths.len() < 5 {
        return None;
    }
    depths.sort_by(f64::total_cmp);
    let at = |p: f64| depths[((depths.len() - 1) as f64 * p).round() as usize];
    Some(DepthRange { near: at(0.02) * (1.0 - DEPTH_MARGIN), far: at(0.98) * (1.0 + DEPTH_MARGIN) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{UnitQuaternion, Vector2};

    /// Writes a Bundler scene of `cams` cameras (one skipped) looking at 20 points.
    fn write_scene(dir: &Path, list_len: usize) -> (Vec<Camera>, Vec<Vector3<f64>>) {
        let (w, h) = (64u32, 48u32);
        let f = 50.0;
        let cams: Vec<Camera> = (0..3)
            .map(|i| {
                let rot = UnitQuaternion::from_euler_angles(0.05 * i as f64, -0.1 * i as f64, 0.02);
                let center = Vector3::new(i as f64 * 0.5, 0.1, -5.0);
                let k = Matrix3::new(
                    f,
                    0.0,
                    w as f64 / 2.0 - 0.5,
                    0.0,
                    f,
                    h as f64 / 2.0 - 0.5,
                    0.0,
                    0.0,
                    1.0,
                );
                Camera::new(k, Pose::from_center(rot, &center)).unwrap()
            })
            .collect();
        let points: Vec<Vector3<f64>> = (0..20)
            .map(|i| {
                Vector3::new(
                    (i % 5) as f64 * 0.3 - 0.6,
                    (i / 5) as f64 * 0.3 - 0.45,
                    (i % 3) as f64 * 0.2,
                )
            })
            .collect();
        let d = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        let mut out = format!("# Bundle file v0.3\n{} {}\n", 4, points.len());
        for (i, c) in cams.iter().enumerate() {
            // Bundler's R and t are D R', D t'.
            let r = d * c.pose.rotation_matrix();
            let t = d * c.pose.translation;
            out += &format!("{f} 0 0\n");
            for row in 0..3 {
                out += &format!("{} {} {}\n", r[(row, 0)], r[(row, 1)], r[(row, 2)]);
            }
            out += &format!("{} {} {}\n", t.x, t.y, t.z);
            if i == 0 {
                out += "0 0 0\n0 0 0\n0 0 0\n0 0 0\n0 0 0\n"; // camera 1: not reconstructed
            }
        }
        for p in &points {
            out += &format!("{} {} {}\n255 255 255\n3 0 0 0 0 2 0 0 0 3 0 0 0\n", p.x, p.y, p.z);
        }
        std::fs::write(dir.join("gt_bundle.out"), out).unwrap();
        let mut list = String::new();
        for i in 0..list_len {
            list += &format!("images/{i}.png\n");
        }
        std::fs::write(dir.join("list.txt"), list).unwrap();
        std::fs::create_dir_all(dir.join("images")).unwrap();
        for i in 0..4 {
            image::RgbImage::new(w, h).save(dir.join(format!("images/{i}.png"))).unwrap();
        }
        (cams, points)
    }

    #[test]
    fn bundler_cameras_convert_to_opencv_axes() {
        let d = tempfile::tempdir().unwrap();
        let (cams, points) = write_scene(d.path(), 4);
        let scene = load(d.path()).unwrap();
        // Camera 1 (all zeros) is skipped.
        assert_eq!(scene.views.iter().map(|v| v.id.as_str()).collect::<Vec<_>>(), ["0", "2", "3"]);
        let pairs = [(0, 0), (1, 1), (2, 2)];
        for (v, c) in pairs {
            let got = &scene.views[v].camera;
            assert!(got.pose.rotation.angle_to(&cams[c].pose.rotation) < 1e-9);
            assert_relative_eq!(got.pose.translation, cams[c].pose.translation, epsilon = 1e-9);
            for p in &points {
                let a: Vector2<f64> = got.project(p).unwrap();
                let b = cams[c].project(p).unwrap();
                assert_relative_eq!(a, b, epsilon = 1e-9);
            }
            assert!(scene.views[v].depth_range.is_some());
        }
    }

    #[test]
    fn fewer_cameras_than_list_is_an_error() {
        let d = tempfile::tempdir().unwrap();
        write_scene(d.path(), 5);
        let msg = load(d.path()).unwrap_err().to_string();
        assert!(
            msg.contains("gt_bundle.out:2")
                && msg.contains("4 cameras")
                && msg.contains("5 images"),
            "{msg}"
        );
    }

    #[test]
    fn counts_and_indices_must_be_integers_that_fit_the_file() {
        let d = tempfile::tempdir().unwrap();
        write_scene(d.path(), 4);
        let path = d.path().join("gt_bundle.out");
        let good = std::fs::read_to_string(&path).unwrap();
        let err = |text: String| {
            std::fs::write(&path, text).unwrap();
            load(d.path()).unwrap_err().to_string()
        };
        // Header counts: huge, negative, fractional.
        let msg = err(good.replacen("4 20\n", "1e15 20\n", 1));
        assert!(
            msg.contains("gt_bundle.out:2") && msg.contains("1000000000000000 cameras"),
            "{msg}"
        );
        let msg = err(good.replacen("4 20\n", "4 -20\n", 1));
        assert!(msg.contains("gt_bundle.out:2") && msg.contains("point count -20"), "{msg}");
        let msg = err(good.replacen("4 20\n", "4 1e300\n", 1));
        assert!(msg.contains("point count 1e300"), "{msg}");
        let msg = err(good.replacen("4 20\n", "4 21\n", 1));
        assert!(msg.contains("ends early"), "{msg}");
        // A view list whose count would overflow 1 + 4 n, and a fractional camera index.
        let msg = err(good.replacen("3 0 0 0 0 2", "1e300 0 0 0 0 2", 1));
        assert!(msg.contains("view count 1e300"), "{msg}");
        let msg = err(good.replacen("3 0 0 0 0 2", "3 0.5 0 0 0 2", 1));
        assert!(msg.contains("camera index 0.5"), "{msg}");
        std::fs::write(&path, good).unwrap();
        assert_eq!(load(d.path()).unwrap().views.len(), 3);
    }

    #[test]
    fn missing_bundle_is_an_error() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("list.txt"), "a.jpg\n").unwrap();
        assert!(load(d.path()).unwrap_err().to_string().contains("no gt_bundle.out"));
    }
}
