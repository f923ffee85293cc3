//! Decoding image files and buffers to 8-bit RGB: PNG and JPEG, upright, with truncated files
//! and images beyond the limits refused.

use std::io::Read as _;
use std::path::Path;

use image::metadata::Orientation;
use image::{ImageDecoder as _, ImageReader};

use super::{MAX_IMAGE_SIDE, PreprocessError, RgbImage, check_image_size, max_image_pixels};
use crate::camera::ImageSize;

/// Reads and decodes an image file (JPEG or PNG; grayscale, RGBA and 16-bit are converted) to
/// 8-bit RGB, upright: its EXIF orientation applied ([`crate::orientation`]), as OpenCV's
/// `imread` and PIL's `ImageOps.exif_transpose` do. The format is detected from the content,
/// not the extension. The file is read
/// with [`crate::io::max_file_bytes`] as its limit, after its first bytes showed a PNG or
/// JPEG signature (so `/dev/zero` fails at once); truncated files and images beyond the
/// limits are errors.
pub fn load_rgb(path: &Path) -> Result<RgbImage, PreprocessError> {
    let read_err = |source| PreprocessError::Read { path: path.to_path_buf(), source };
    let max_bytes = crate::io::max_file_bytes().map_err(PreprocessError::Limit)?;
    let mut file = std::fs::File::open(path).map_err(read_err)?;
    let meta = file.metadata().map_err(read_err)?;
    if meta.is_dir() {
        return Err(read_err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a folder, not an image file",
        )));
    }
    let mut head = Vec::with_capacity(16);
    (&mut file).take(16).read_to_end(&mut head).map_err(read_err)?;
    image_format(&head, path)?;
    let rest = crate::io::read_stream_limited(
        file,
        meta.is_file().then_some(meta.len()),
        max_bytes.saturating_sub(head.len() as u64),
    )
    .map_err(read_err)?;
    head.extend_from_slice(&rest);
    decode_rgb_named(&head, path)
}

/// Decodes an encoded image (JPEG or PNG) from memory to 8-bit RGB, upright (its EXIF
/// orientation applied, as [`load_rgb`]).
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage, PreprocessError> {
    decode_rgb_named(bytes, Path::new("<memory>"))
}

/// The format of encoded image data from its signature: PNG or JPEG, else an error.
fn image_format(bytes: &[u8], path: &Path) -> Result<image::ImageFormat, PreprocessError> {
    match image::guess_format(bytes) {
        Ok(f @ (image::ImageFormat::Png | image::ImageFormat::Jpeg)) => Ok(f),
        _ => Err(PreprocessError::UnknownFormat {
            path: path.to_path_buf(),
            head: bytes.iter().take(8).map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" "),
        }),
    }
}

fn decode_rgb_named(bytes: &[u8], path: &Path) -> Result<RgbImage, PreprocessError> {
    let format = image_format(bytes, path)?;
    let complete = match format {
        image::ImageFormat::Png => png_is_complete(bytes),
        _ => jpeg_is_complete(bytes),
    };
    if !complete {
        let format = if format == image::ImageFormat::Png { "PNG" } else { "JPEG" };
        return Err(PreprocessError::Truncated {
            path: path.to_path_buf(),
            format,
            bytes: bytes.len(),
        });
    }
    let decode_err = |source| PreprocessError::Decode { path: path.to_path_buf(), source };
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    // The header first: sizes beyond the limits fail before the decoder allocates.
    let (width, height) = reader().into_dimensions().map_err(decode_err)?;
    let max_pixels = max_image_pixels()?;
    check_image_size(ImageSize::new(width, height), &format!("image {}", path.display()))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    // 16-bit RGBA is 8 bytes a pixel, plus the decoders' working memory.
    limits.max_alloc = Some(max_pixels.saturating_mul(8).saturating_add(1 << 26));
    let mut reader = reader();
    reader.limits(limits.clone());
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    // An unreadable EXIF block is no orientation (crate::orientation): decoded as stored.
    let orientation = decoder.orientation().unwrap_or(Orientation::NoTransforms);
    limits.reserve(decoder.total_bytes()).map_err(decode_err)?;
    let decoded = image::DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    // Turned after the conversion to 8-bit RGB, the smallest copy.
    let mut rgb = image::DynamicImage::ImageRgb8(decoded.into_rgb8());
    rgb.apply_orientation(orientation);
    Ok(rgb.into_rgb8())
}

/// Whether PNG data holds its chunks up to `IEND` (data after it is allowed). The decoder
/// checks each chunk's CRC and content; this only finds where the file was cut.
fn png_is_complete(bytes: &[u8]) -> bool {
    let mut pos = 8usize;
    while let Some(header) = bytes.get(pos..pos + 8) {
        let len = u32::from_be_bytes([header[0], header[1], header[2], header[3]]) as usize;
        let end = pos.saturating_add(12).saturating_add(len);
        if end > bytes.len() {
            return false;
        }
        if &header[4..8] == b"IEND" {
            return true;
        }
        pos = end;
    }
    false
}

/// Whether JPEG data holds its markers up to `EOI` (data after it is allowed): segments are
/// skipped by their length, entropy-coded data up to the next marker (`FF` followed by
/// anything but `00`, a restart marker or fill). Junk between segments is skipped as
/// libjpeg does.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let mut pos = 2usize; // after SOI
    loop {
        // The next marker: skip junk, then fill bytes.
        while pos < bytes.len() && bytes[pos] != 0xFF {
            pos += 1;
        }
        while pos < bytes.len() && bytes[pos] == 0xFF {
            pos += 1;
        }
        let Some(&marker) = bytes.get(pos) else { return false };
        pos += 1;
        match marker {
            0xD9 => return true,                   // EOI
            0x00 | 0x01 | 0xD0..=0xD8 => continue, // stuffing, TEM, RSTn, SOI: no length
            _ => {}
        }
        let Some(len) =
            bytes.get(pos..pos + 2).map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
        else {
            return false;
        };
        if len < 2 || pos + len > bytes.len() {
            return false;
        }
        pos += len;
        if marker == 0xDA {
            // Start of scan: entropy-coded data up to the next real marker.
            loop {
                let Some(&b) = bytes.get(pos) else { return false };
                if b != 0xFF {
                    pos += 1;
                    continue;
                }
                match bytes.get(pos + 1) {
                    None => return false,
                    Some(0x00 | 0xD0..=0xD7) => pos += 2,
                    Some(0xFF) => pos += 1,
                    Some(_) => break,
                }
            }
        }
    }
}

/// Builds an RGB image from an interleaved 8-bit buffer of `channels` per pixel, row-major
/// (HWC): 1 (gray), 3 (RGB) or 4 (RGBA, alpha dropped).
pub fn rgb_from_interleaved(
    size: ImageSize,
    channels: usize,
    data: &[u8],
) -> Result<RgbImage, PreprocessError> {
    let expected =
        (size.width as usize).saturating_mul(size.height as usize).saturating_mul(channels);
    if !matches!(channels, 1 | 3 | 4) || data.len() != expected {
        return Err(PreprocessError::BufferSize { size, channels, expected, got: data.len() });
    }
    check_image_size(size, "image")?;
    let rgb: Vec<u8> = match channels {
        3 => data.to_vec(),
        1 => data.iter().flat_map(|&g| [g, g, g]).collect(),
        _ => data.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
    };
    RgbImage::from_raw(size.width, size.height, rgb).ok_or(PreprocessError::BufferSize {
        size,
        channels,
        expected,
        got: data.len(),
    })
}

/// What an image file's header says: its stored size and its EXIF orientation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageHeader {
    /// Width and height as stored.
    pub stored: ImageSize,
    /// The EXIF orientation ([`Orientation::NoTransforms`] where there is none or it is
    /// invalid).
    pub orientation: Orientation,
}

impl ImageHeader {
    /// The size of the image as relpose decodes it (upright).
    pub fn upright_size(&self) -> ImageSize {
        crate::orientation::upright_size(self.orientation, self.stored)
    }
}

/// Reads an image file's size and EXIF orientation without decoding its pixels.
pub fn read_header(path: &Path) -> Result<ImageHeader, PreprocessError> {
    let read_err = |source| PreprocessError::Read { path: path.to_path_buf(), source };
    let decode_err = |source| PreprocessError::Decode { path: path.to_path_buf(), source };
    let reader =
        ImageReader::open(path).map_err(read_err)?.with_guessed_format().map_err(read_err)?;
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    let (width, height) = decoder.dimensions();
    let orientation = decoder.orientation().unwrap_or(Orientation::NoTransforms);
    Ok(ImageHeader { stored: ImageSize::new(width, height), orientation })
}
