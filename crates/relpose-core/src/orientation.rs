//! EXIF orientation: images are taken upright, as displayed.
//!
//! A camera (a phone, most cameras held on end) may store the pixels as the sensor read them
//! and say in the EXIF tag `Orientation` (0x0112; in a JPEG's APP1 segment or a PNG's
//! `eXIf` chunk) how to turn them for display. relpose applies that tag on decode, everywhere
//! an image file is read ([`crate::preprocess::load_rgb`] and
//! [`crate::preprocess::decode_rgb`]: the CNN, XFeat, retrieval, the Python binding's paths),
//! and where only an image's size is read ([`crate::preprocess::read_header`],
//! [`crate::preprocess::ImageHeader::upright_size`]):
//! the same frame as OpenCV's `imread` and PIL's `ImageOps.exif_transpose`. Intrinsics a user
//! gives are for that upright frame; EXIF focal lengths become K for the upright size.
//!
//! The value is read by the `image` crate (IFD0's first `Orientation` entry of type SHORT and
//! count 1). A value outside 1..=8 (0, 9, ...), an entry of another type and an EXIF block
//! that cannot be parsed (truncated, garbage) mean "as stored": the image decodes as its
//! pixels are stored, and is not refused, as in other viewers.
//!
//! Geometry: [`pixel_map`] is the homogeneous map `A` of a stored pixel to its upright pixel
//! (pixel centres at integers, from the top-left). For the rotations (EXIF 3, 6, 8) the camera
//! turns about its optical axis: `A K = K' Rz` with `Rz` = [`camera_rotation`], so a camera
//! `K [R | t]` of the stored image is `K' [Rz R | Rz t]` for the upright one
//! ([`upright_camera`]). The mirrored orientations (2, 4, 5, 7) have no such camera (`det A` is
//! -1: a mirror image is what no rotated pinhole camera sees), so [`upright_camera`] returns
//! `None` for them; a plain image is still decoded upright.

pub use image::metadata::Orientation;
use nalgebra::{Matrix3, UnitQuaternion};

use crate::camera::{Camera, CameraError, ImageSize};
use crate::pose::Pose;

/// All eight orientations, in EXIF order (1 to 8).
pub const ALL: [Orientation; 8] = [
    Orientation::NoTransforms,
    Orientation::FlipHorizontal,
    Orientation::Rotate180,
    Orientation::FlipVertical,
    Orientation::Rotate90FlipH,
    Orientation::Rotate90,
    Orientation::Rotate270FlipH,
    Orientation::Rotate270,
];

/// Whether the upright image has the stored one's width as its height (EXIF 5 to 8).
pub fn swaps_sides(orientation: Orientation) -> bool {
    orientation.to_exif() >= 5
}

/// Whether the orientation mirrors the image (EXIF 2, 4, 5, 7): no rotation of the camera
/// gives it.
pub fn is_mirrored(orientation: Orientation) -> bool {
    matches!(orientation.to_exif(), 2 | 4 | 5 | 7)
}

/// The size of the upright image of a stored image of `stored`.
pub fn upright_size(orientation: Orientation, stored: ImageSize) -> ImageSize {
    if swaps_sides(orientation) { ImageSize::new(stored.height, stored.width) } else { stored }
}

/// The homogeneous pixel map `A` of an image stored as `stored`: `upright = A * stored`, pixel
/// centres at integers from the top-left (what [`image::DynamicImage::apply_orientation`]
/// does to the pixels).
pub fn pixel_map(orientation: Orientation, stored: ImageSize) -> Matrix3<f64> {
    // The last column and row, as the images' last pixel centres.
    let (w1, h1) = (f64::from(stored.width) - 1.0, f64::from(stored.height) - 1.0);
    let (a, b, c, d, e, f) = match orientation {
        Orientation::NoTransforms => (1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
        Orientation::FlipHorizontal => (-1.0, 0.0, w1, 0.0, 1.0, 0.0),
        Orientation::Rotate180 => (-1.0, 0.0, w1, 0.0, -1.0, h1),
        Orientation::FlipVertical => (1.0, 0.0, 0.0, 0.0, -1.0, h1),
        // transpose: (x, y) -> (y, x)
        Orientation::Rotate90FlipH => (0.0, 1.0, 0.0, 1.0, 0.0, 0.0),
        // 90 degrees clockwise: (x, y) -> (h - 1 - y, x)
        Orientation::Rotate90 => (0.0, -1.0, h1, 1.0, 0.0, 0.0),
        // transverse: (x, y) -> (h - 1 - y, w - 1 - x)
        Orientation::Rotate270FlipH => (0.0, -1.0, h1, -1.0, 0.0, w1),
        // 90 degrees counter-clockwise: (x, y) -> (y, w - 1 - x)
        Orientation::Rotate270 => (0.0, 1.0, 0.0, -1.0, 0.0, w1),
    };
    Matrix3::new(a, b, c, d, e, f, 0.0, 0.0, 1.0)
}

/// The rotation about the optical axis that turns the stored image's camera frame into the
/// upright image's (`x_up = Rz x_stored`): the linear part of [`pixel_map`]; `None` for the
/// mirrored orientations.
pub fn camera_rotation(orientation: Orientation) -> Option<Matrix3<f64>> {
    if is_mirrored(orientation) {
        return None;
    }
    let mut rz = pixel_map(orientation, ImageSize::new(1, 1));
    rz[(0, 2)] = 0.0;
    rz[(1, 2)] = 0.0;
    Some(rz)
}

/// The camera of the upright image, given the camera of an image stored as `stored` (the size
/// its K is for): `K' = A K Rz^T`, `R' = Rz R`, `t' = Rz t`, so that it projects every point
/// to the upright pixel of its stored pixel. `Ok(None)` for the mirrored orientations. A skewed
/// K turned by 90 degrees has its skew below the diagonal; that camera is re-decomposed from
/// `A K [R | t]` (its rotation then differs from `Rz R` by the skew's small angle). An error
/// only where `camera` itself is invalid (a K that [`Camera::new`] would refuse).
pub fn upright_camera(
    camera: &Camera,
    orientation: Orientation,
    stored: ImageSize,
) -> Result<Option<Camera>, CameraError> {
    let Some(rz) = camera_rotation(orientation) else { return Ok(None) };
    let a = pixel_map(orientation, stored);
    let k = a * camera.k * rz.transpose();
    let turn = Pose::new(
        UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(rz)),
        nalgebra::Vector3::zeros(),
    );
    let pose = turn.compose(&camera.pose);
    if k[(1, 0)] == 0.0 {
        return Camera::new(k, pose).map(Some);
    }
    Camera::from_projection(&(a * camera.projection())).map(Some)
}

#[cfg(test)]
mod tests;
