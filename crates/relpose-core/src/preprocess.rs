//! Image preprocessing for the models: decoding to RGB, resizing and cropping per a model's
//! [`InputPolicy`], and normalisation into a CHW float tensor.
//!
//! The policy is stored in the encoder's ONNX `metadata_props` (docs/FORMATS.md):
//! `relpose.input_size` (`WxH` or `dynamic`), `relpose.resize` (`squash` or `shorter-crop`),
//! `relpose.resize_shorter`, `relpose.mean`, `relpose.std`; the keys and their parsing
//! ([`InputPolicy::from_metadata`]) live with the model format in [`crate::model::format`].
//! Training calls the same code through the Python binding `relpose._relpose.prepare_image`,
//! so the model sees identical inputs in training and inference.
//!
//! Resizing uses `fast_image_resize` with a bilinear convolution filter whose support grows
//! with the scale factor, so downscaling is antialiased (as PIL's `BILINEAR`).
//!
//! # Limits
//!
//! Every image (decoded from a file, given as pixels, prepared, or rendered by `synth`) has at
//! most [`MAX_IMAGE_SIDE`] (65,535, JPEG's own limit) pixels a side and [`max_image_pixels`]
//! pixels in all: [`DEFAULT_MAX_IMAGE_PIXELS`] (100 megapixels), or the environment variable
//! `RELPOSE_MAX_IMAGE_PIXELS` where a user needs more. Image files are read with
//! [`crate::io::max_file_bytes`] as their size limit. Larger inputs are a
//! [`PreprocessError::TooLarge`] before anything big is allocated. The resizer's own
//! temporary image is at most `sqrt(source pixels x output pixels)`, so within the same limit
//! (see [`prepare_at`]). Truncated PNG and JPEG files are an error
//! ([`PreprocessError::Truncated`]), not an image whose missing part is grey.

mod decode;
mod policy;
mod prepare;

pub use decode::{ImageHeader, decode_rgb, load_rgb, read_header, rgb_from_interleaved};
pub use image::RgbImage;
pub use policy::{
    CropOffset, InputPolicy, KEY_MEAN, KEY_RESIZE_SHORTER, KEY_STD, ResizeKind, ResizeMode,
};
pub(crate) use policy::{invalid, join3};
pub use prepare::{ChwImage, prepare, prepare_at};

use std::path::PathBuf;

use crate::camera::ImageSize;

/// The largest side of any image, in pixels (JPEG's own limit).
pub const MAX_IMAGE_SIDE: u32 = 65_535;
/// The default largest number of pixels of any image: 100 megapixels.
pub const DEFAULT_MAX_IMAGE_PIXELS: u64 = 100_000_000;
/// The environment variable that overrides [`DEFAULT_MAX_IMAGE_PIXELS`].
pub const MAX_IMAGE_PIXELS_ENV: &str = "RELPOSE_MAX_IMAGE_PIXELS";

/// ImageNet per-channel mean of RGB in [0, 1].
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet per-channel standard deviation of RGB in [0, 1].
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Why an image could not be read or prepared, or a policy not parsed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PreprocessError {
    /// The image file could not be opened or read.
    #[error("reading image {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The image file could not be decoded.
    #[error("decoding image {path}: {source}")]
    Decode {
        /// The file (or `<memory>` for bytes).
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: image::ImageError,
    },
    /// A pixel buffer does not match its stated size.
    #[error(
        "pixel buffer has {got} bytes, expected {expected} for {size} with {channels} channels"
    )]
    BufferSize {
        /// The stated size.
        size: ImageSize,
        /// Channels per pixel.
        channels: usize,
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// An image or target size has a zero side.
    #[error("image size {size} has a zero side")]
    EmptyImage {
        /// The size.
        size: ImageSize,
    },
    /// A crop offset does not fit into the resized image.
    #[error("crop {crop} at offset ({x}, {y}) does not fit into the resized image {resized}")]
    CropOutside {
        /// The crop size (the model's input size).
        crop: ImageSize,
        /// Offset x in resized pixels.
        x: u32,
        /// Offset y in resized pixels.
        y: u32,
        /// The size of the image after resizing.
        resized: ImageSize,
    },
    /// A metadata key is missing.
    #[error("model metadata lacks `{key}`")]
    MissingKey {
        /// The key.
        key: &'static str,
    },
    /// A resize mode name is neither `squash` nor `shorter-crop`.
    #[error("unknown resize mode {name:?} (expected `squash` or `shorter-crop`)")]
    UnknownResize {
        /// The name given.
        name: String,
    },
    /// A metadata value could not be parsed.
    #[error("model metadata `{key}` = {value:?} is invalid: {reason}")]
    InvalidValue {
        /// The key.
        key: &'static str,
        /// The value found.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The file ends before the image data does (a cut download or copy).
    #[error(
        "image {path} is truncated: its {format} data ends after {bytes} bytes, before the \
         end-of-image marker"
    )]
    Truncated {
        /// The file (or `<memory>` for bytes).
        path: PathBuf,
        /// `PNG` or `JPEG`.
        format: &'static str,
        /// The length of the data.
        bytes: usize,
    },
    /// The data is not a PNG or JPEG image.
    #[error("{path} is not a PNG or JPEG image (it starts with bytes {head})")]
    UnknownFormat {
        /// The file (or `<memory>` for bytes).
        path: PathBuf,
        /// Its first bytes, in hex.
        head: String,
    },
    /// An image or target size is beyond the limits (module documentation, "Limits").
    #[error(
        "{what} of {size} ({pixels} pixels) is too large: the limit is {side} pixels a side and \
         {max_pixels} pixels in all (set {env} to allow more pixels)",
        side = MAX_IMAGE_SIDE,
        env = MAX_IMAGE_PIXELS_ENV
    )]
    TooLarge {
        /// What is too large (`image path/x.png`, `input size`, ...).
        what: String,
        /// Its size.
        size: ImageSize,
        /// Its pixel count.
        pixels: u64,
        /// The pixel limit in force.
        max_pixels: u64,
    },
    /// A limit's environment variable is invalid.
    #[error("{0}")]
    Limit(#[source] std::io::Error),
    /// The resizer failed (should not happen for valid sizes).
    #[error("resizing {from} to {to}: {reason}")]
    Resize {
        /// Source size.
        from: ImageSize,
        /// Target size.
        to: ImageSize,
        /// The resizer's message.
        reason: String,
    },
}

/// The pixel limit in force: `RELPOSE_MAX_IMAGE_PIXELS` when set, else
/// [`DEFAULT_MAX_IMAGE_PIXELS`].
pub fn max_image_pixels() -> Result<u64, PreprocessError> {
    crate::io::env_limit(MAX_IMAGE_PIXELS_ENV, DEFAULT_MAX_IMAGE_PIXELS)
        .map_err(PreprocessError::Limit)
}

/// Checks that an image size is within the limits (module documentation, "Limits"); `what`
/// names the image in the error.
pub fn check_image_size(size: ImageSize, what: &str) -> Result<(), PreprocessError> {
    let max_pixels = max_image_pixels()?;
    let pixels = u64::from(size.width) * u64::from(size.height);
    if size.width > MAX_IMAGE_SIDE || size.height > MAX_IMAGE_SIDE || pixels > max_pixels {
        return Err(PreprocessError::TooLarge { what: what.to_owned(), size, pixels, max_pixels });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
