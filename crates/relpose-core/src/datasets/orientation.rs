//! Ground truth in the upright frame: one pass over any reader's views.
//!
//! relpose decodes every image upright, its EXIF orientation applied
//! ([`crate::orientation`]). A dataset's cameras are for the pixels as stored (COLMAP does not
//! apply EXIF orientation: its `cameras.txt` width and height are the stored ones; DTU,
//! MVSNet, Bundler, Strecha and Middlebury images carry no orientation). [`upright`] turns
//! each view whose image is stored rotated (EXIF 3, 6, 8) into the upright frame: K, the
//! world-to-camera rotation and translation and the image size
//! ([`crate::orientation::upright_camera`]), so that ground truth, pair lists and estimates
//! all refer to the images as relpose decodes them. A mirrored image (EXIF 2, 4, 5, 7) has no
//! camera that sees it, so a view with one is refused ([`DatasetError::Mirrored`]).
//!
//! The readers return their views as stored; [`super::load`] applies this pass, and so must
//! every caller of a reader's own `load`/`read` (the CLI's `relpose pairs` and the Python
//! binding do).
//!
//! A view's [`super::Distortion`] coefficients are kept as the dataset gives them: radial terms
//! do not change under a turn about the optical axis; tangential ones (`p1`, `p2`) would, and
//! relpose models no distortion.

use std::path::Path;

use super::{DatasetError, Scene, View};
use crate::orientation::{self, Orientation};

/// The scene with every view in the upright frame of its image (module documentation). Apply
/// it once, to views as a reader returned them: a view already upright is turned again.
pub fn upright(mut scene: Scene) -> Result<Scene, DatasetError> {
    for view in &mut scene.views {
        upright_view(view)?;
    }
    Ok(scene)
}

/// Turns one view into its image's upright frame, if its image is stored turned.
fn upright_view(view: &mut View) -> Result<(), DatasetError> {
    let Some(path) = &view.image else { return Ok(()) };
    let orientation = image_orientation(path);
    if orientation == Orientation::NoTransforms {
        return Ok(());
    }
    let camera = orientation::upright_camera(&view.camera, orientation, view.image_size)
        .map_err(|e| DatasetError::camera(path, 0, e))?
        .ok_or_else(|| DatasetError::Mirrored {
            path: path.clone(),
            orientation: orientation.to_exif(),
        })?;
    view.camera = camera;
    view.image_size = orientation::upright_size(orientation, view.image_size);
    Ok(())
}

/// An image's EXIF orientation; an image whose header cannot be read is left as the reader
/// left it (the reader decides whether its image must be readable; decoding it fails later
/// with its own error).
fn image_orientation(path: &Path) -> Orientation {
    crate::preprocess::read_header(path).map_or(Orientation::NoTransforms, |h| h.orientation)
}

#[cfg(test)]
mod tests {
    use image::ImageEncoder as _;
    use nalgebra::{Matrix3, UnitQuaternion, Vector3};

    use super::*;
    use crate::camera::{Camera, ImageSize};
    use crate::pose::{Pose, RelativePose};

    /// A `w x h` PNG stored with EXIF orientation `value` (a TIFF block with one entry).
    fn png(path: &Path, w: u32, h: u32, value: u16) {
        let mut exif = b"MM\0\x2a\0\0\0\x08\0\x01\x01\x12\0\x03\0\0\0\x01".to_vec();
        exif.extend(value.to_be_bytes());
        exif.extend([0; 6]);
        let mut out = Vec::new();
        let mut encoder = image::codecs::png::PngEncoder::new(&mut out);
        encoder.set_exif_metadata(exif).unwrap();
        let pixels = vec![128u8; (w * h * 3) as usize];
        encoder.write_image(&pixels, w, h, image::ExtendedColorType::Rgb8).unwrap();
        std::fs::write(path, out).unwrap();
    }

    fn view(id: &str, image: Option<&Path>, pose: Pose) -> View {
        let k = Matrix3::new(300.0, 0.0, 31.5, 0.0, 310.0, 23.5, 0.0, 0.0, 1.0);
        View {
            id: id.into(),
            image: image.map(Path::to_path_buf),
            camera: Camera::new(k, pose).unwrap(),
            image_size: ImageSize::new(64, 48),
            depth_range: None,
            distortion: None,
        }
    }

    #[test]
    fn turned_views_move_into_the_upright_frame_and_mirrored_ones_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p1 = Pose::new(
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.05),
            Vector3::new(0.3, 0.0, 1.0),
        );
        let p2 = Pose::new(
            UnitQuaternion::from_euler_angles(-0.1, 0.3, 0.2),
            Vector3::new(-0.5, 0.1, 1.2),
        );
        let mut views = Vec::new();
        for (i, value) in [1u16, 3, 6, 8].into_iter().enumerate() {
            let path = dir.path().join(format!("{i}.png"));
            png(&path, 64, 48, value);
            views.push(view(&format!("v{i}"), Some(&path), if i == 0 || i == 3 { p1 } else { p2 }));
        }
        views.push(view("no image", None, p2));
        let scene = Scene { name: "s".into(), views: views.clone() };
        let up = upright(scene).unwrap();
        // 1 and no image: unchanged
        assert_eq!(up.views[0], views[0]);
        assert_eq!(up.views[4], views[4]);
        for (i, value) in [(1, 3u8), (2, 6), (3, 8)] {
            let o = Orientation::from_exif(value).unwrap();
            let (before, after) = (&views[i], &up.views[i]);
            assert_eq!(after.image_size, orientation::upright_size(o, before.image_size));
            // a point seen at a stored pixel is seen at its upright pixel
            let x = Vector3::new(0.1, -0.2, 4.0);
            let stored = before.camera.project(&x).unwrap();
            let a = orientation::pixel_map(o, before.image_size);
            let expected = a * Vector3::new(stored.x, stored.y, 1.0);
            assert!((after.camera.project(&x).unwrap() - expected.xy()).norm() < 1e-9);
        }
        // The pair (0: upright, 2: EXIF 6): the relative rotation turns by camera 2's Rz.
        let rel =
            |a: &View, b: &View| RelativePose::between(&a.camera.pose, &b.camera.pose).unwrap();
        let rz = orientation::camera_rotation(Orientation::Rotate90).unwrap();
        let (r0, r1) = (rel(&views[0], &views[2]), rel(&up.views[0], &up.views[2]));
        let expected = rz * r0.rotation.to_rotation_matrix().into_inner();
        assert!((r1.rotation.to_rotation_matrix().into_inner() - expected).norm() < 1e-9);

        for value in [2u16, 4, 5, 7] {
            let path = dir.path().join(format!("m{value}.png"));
            png(&path, 64, 48, value);
            let scene = Scene { name: "m".into(), views: vec![view("m", Some(&path), p1)] };
            let err = upright(scene).unwrap_err();
            assert!(
                matches!(&err, DatasetError::Mirrored { orientation, .. } if u16::from(*orientation) == value),
                "{err}"
            );
            let msg = err.to_string();
            assert!(
                msg.contains(&format!("m{value}.png")) && msg.contains(&value.to_string()),
                "{msg}"
            );
        }
    }

    #[test]
    fn unreadable_images_are_left_to_the_reader() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.jpg");
        std::fs::write(&junk, b"no image").unwrap();
        let views = vec![
            view("a", Some(&junk), Pose::identity()),
            view("b", Some(&dir.path().join("gone.png")), Pose::identity()),
        ];
        let scene = Scene { name: "s".into(), views: views.clone() };
        assert_eq!(upright(scene).unwrap().views, views);
    }
}
