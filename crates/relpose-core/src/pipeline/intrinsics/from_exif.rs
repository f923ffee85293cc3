//! K from an image file's EXIF focal length ([`exif_intrinsics`]).

use std::io::Read as _;
use std::path::Path;

use nalgebra::Matrix3;

use super::k_from_params;
use crate::camera::ImageSize;

/// The most of an image file read for its EXIF: a JPEG's EXIF segment precedes its image
/// data and is at most 64 KiB.
const EXIF_READ_BYTES: u64 = 1 << 20;

/// The diagonal of a 35 mm frame (36 x 24 mm), mm: `FocalLengthIn35mmFilm` is the focal
/// length giving the same field of view over the diagonal.
pub(super) const FRAME_35MM_DIAGONAL_MM: f64 = 43.266_615_305_567_87;

/// K of an image of `size` from the EXIF of the file at `path`: the focal length from
/// `FocalLength` and `FocalPlaneX/YResolution` (scaled to the stored width when
/// `PixelX/YDimension` says the image was resized), else from `FocalLengthIn35mmFilm` (over
/// the diagonal); the principal point at the image centre. `None` when the file has no
/// EXIF, unreadable EXIF, or no finite, positive focal length.
///
/// `size` is the image as relpose decodes it, upright ([`crate::orientation`]); the EXIF
/// focal-plane resolutions are of the stored image's axes, so for an orientation that swaps
/// the sides (EXIF 5 to 8) they are computed for the stored size and fx and fy swapped.
pub fn exif_intrinsics(path: &Path, size: ImageSize) -> Option<Matrix3<f64>> {
    let mut bytes = Vec::new();
    std::fs::File::open(path).ok()?.take(EXIF_READ_BYTES).read_to_end(&mut bytes).ok()?;
    let exif = exif::Reader::new().read_from_container(&mut std::io::Cursor::new(bytes)).ok()?;
    let (fx, fy) = if swaps_sides(&exif) {
        let (fx, fy) = exif_focal_px(&exif, ImageSize::new(size.height, size.width))?;
        (fy, fx)
    } else {
        exif_focal_px(&exif, size)?
    };
    let centre = |side: u32| (f64::from(side) - 1.0) / 2.0;
    Some(k_from_params([fx, fy, centre(size.width), centre(size.height)]))
}

/// Whether IFD0's `Orientation` swaps the image's sides (5 to 8), read as the decoder reads
/// it ([`crate::orientation`]: one SHORT; anything else is no orientation).
fn swaps_sides(exif: &exif::Exif) -> bool {
    let field = exif.get_field(exif::Tag::Orientation, exif::In::PRIMARY);
    matches!(field.map(|f| &f.value), Some(exif::Value::Short(v)) if v.len() == 1 && (5..=8).contains(&v[0]))
}

fn rational(exif: &exif::Exif, tag: exif::Tag) -> Option<f64> {
    let field = exif.get_field(tag, exif::In::PRIMARY)?;
    let v = match &field.value {
        exif::Value::Rational(v) => v.first()?.to_f64(),
        exif::Value::SRational(v) => v.first()?.to_f64(),
        other => f64::from(other.get_uint(0)?),
    };
    (v.is_finite() && v > 0.0).then_some(v)
}

fn uint(exif: &exif::Exif, tag: exif::Tag) -> Option<u32> {
    exif.get_field(tag, exif::In::PRIMARY)?.value.get_uint(0).filter(|&v| v > 0)
}

/// The focal lengths (fx, fy) in pixels of an image of `size` that `exif` describes.
fn exif_focal_px(exif: &exif::Exif, size: ImageSize) -> Option<(f64, f64)> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    // finite and positive only: whether it is plausible is checked where K is resolved, which
    // says so instead of dropping it
    let plausible = |f: f64| f.is_finite() && f > 0.0;
    let from_plane = || -> Option<(f64, f64)> {
        let f_mm = rational(exif, exif::Tag::FocalLength)?;
        let unit_mm = match uint(exif, exif::Tag::FocalPlaneResolutionUnit).unwrap_or(2) {
            2 => 25.4,
            3 => 10.0,
            4 => 1.0,
            5 => 1e-3,
            _ => return None,
        };
        let xres = rational(exif, exif::Tag::FocalPlaneXResolution)?;
        let yres = rational(exif, exif::Tag::FocalPlaneYResolution).unwrap_or(xres);
        // the resolutions are of the sensor's full image, PixelX/YDimension wide and high
        let sx = uint(exif, exif::Tag::PixelXDimension).map_or(1.0, |d| w / f64::from(d));
        let sy = uint(exif, exif::Tag::PixelYDimension).map_or(sx, |d| h / f64::from(d));
        let (fx, fy) = (f_mm * xres / unit_mm * sx, f_mm * yres / unit_mm * sy);
        (plausible(fx) && plausible(fy)).then_some((fx, fy))
    };
    let from_35mm = || -> Option<(f64, f64)> {
        let f35 = f64::from(uint(exif, exif::Tag::FocalLengthIn35mmFilm)?);
        let f = f35 * w.hypot(h) / FRAME_35MM_DIAGONAL_MM;
        plausible(f).then_some((f, f))
    };
    from_plane().or_else(from_35mm)
}
