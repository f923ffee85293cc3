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

use std::io::Read as _;
use std::path::{Path, PathBuf};

use fast_image_resize::images::Image as FirImage;
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};
use image::ImageDecoder as _;
pub use image::RgbImage;

use crate::camera::ImageSize;
use crate::model::format::{KEY_MEAN, KEY_RESIZE_SHORTER, KEY_STD};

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

/// How an image is brought to the model's input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResizeMode {
    /// Resize the whole image to W x H (independent scale per axis), as the paper does for DTU.
    Squash,
    /// Resize the shorter side to `shorter` keeping the aspect ratio, then crop W x H (centred
    /// unless an explicit offset is given).
    ShorterCrop {
        /// The shorter side after resizing, in pixels.
        shorter: u32,
    },
}

impl ResizeMode {
    /// The mode's kind, without its parameters.
    pub const fn kind(self) -> ResizeKind {
        match self {
            Self::Squash => ResizeKind::Squash,
            Self::ShorterCrop { .. } => ResizeKind::ShorterCrop,
        }
    }
}

/// The kind of a [`ResizeMode`], by name: `squash` or `shorter-crop`, the values of
/// `relpose.resize` and of the binding's `resize=`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResizeKind {
    /// [`ResizeMode::Squash`].
    Squash,
    /// [`ResizeMode::ShorterCrop`].
    ShorterCrop,
}

impl ResizeKind {
    /// The name in model metadata and the binding.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Squash => "squash",
            Self::ShorterCrop => "shorter-crop",
        }
    }
}

impl std::fmt::Display for ResizeKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ResizeKind {
    type Err = PreprocessError;

    /// `squash` or `shorter-crop`: the one reader of resize names.
    fn from_str(text: &str) -> Result<Self, PreprocessError> {
        [Self::Squash, Self::ShorterCrop]
            .into_iter()
            .find(|k| k.name() == text)
            .ok_or_else(|| PreprocessError::UnknownResize { name: text.to_owned() })
    }
}

/// A model's input policy: size, resize mode and normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputPolicy {
    /// The input size W x H, or `None` when the encoder takes any size (`dynamic`): then
    /// `Squash` keeps the image's own size and `ShorterCrop` resizes without cropping.
    pub size: Option<ImageSize>,
    /// The resize mode.
    pub resize: ResizeMode,
    /// Per-channel mean of RGB in [0, 1].
    pub mean: [f32; 3],
    /// Per-channel standard deviation of RGB in [0, 1].
    pub std: [f32; 3],
}

impl Default for InputPolicy {
    /// The paper's policy: 227 x 227, squash, ImageNet normalisation.
    fn default() -> Self {
        Self {
            size: Some(ImageSize::new(227, 227)),
            resize: ResizeMode::Squash,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }
}

impl InputPolicy {
    /// A fixed-size `squash` policy with ImageNet normalisation.
    pub fn squash(width: u32, height: u32) -> Self {
        Self { size: Some(ImageSize::new(width, height)), ..Self::default() }
    }

    /// A fixed-size `shorter-crop` policy with ImageNet normalisation.
    pub fn shorter_crop(width: u32, height: u32, shorter: u32) -> Self {
        Self {
            size: Some(ImageSize::new(width, height)),
            resize: ResizeMode::ShorterCrop { shorter },
            ..Self::default()
        }
    }

    /// The same policy with another normalisation.
    pub fn with_normalisation(self, mean: [f32; 3], std: [f32; 3]) -> Self {
        Self { mean, std, ..self }
    }

    /// Checks sizes (positive, within the limits of the module documentation) and
    /// normalisation values.
    pub fn validate(&self) -> Result<(), PreprocessError> {
        if let Some(size) = self.size {
            if size.width == 0 || size.height == 0 {
                return Err(PreprocessError::EmptyImage { size });
            }
            check_image_size(size, "input size")?;
        }
        if let ResizeMode::ShorterCrop { shorter } = self.resize {
            if shorter == 0 {
                return Err(invalid(KEY_RESIZE_SHORTER, "0", "must be positive"));
            }
            if shorter > MAX_IMAGE_SIDE {
                return Err(invalid(
                    KEY_RESIZE_SHORTER,
                    &shorter.to_string(),
                    &format!("larger than the largest image side, {MAX_IMAGE_SIDE}"),
                ));
            }
            if let Some(size) = self.size
                && shorter < size.width.min(size.height)
            {
                return Err(invalid(
                    KEY_RESIZE_SHORTER,
                    &shorter.to_string(),
                    &format!("smaller than the input size {size}, the crop would not fit"),
                ));
            }
        }
        if !self.mean.iter().all(|m| m.is_finite()) {
            return Err(invalid(KEY_MEAN, &join3(&self.mean), "must be finite"));
        }
        if !self.std.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(invalid(KEY_STD, &join3(&self.std), "must be finite and positive"));
        }
        Ok(())
    }

    /// The size of an image of `size` after resizing, before any crop.
    pub fn resized_size(&self, size: ImageSize) -> ImageSize {
        match (self.resize, self.size) {
            (ResizeMode::Squash, Some(target)) => target,
            (ResizeMode::Squash, None) => size,
            (ResizeMode::ShorterCrop { shorter }, _) => {
                let (w, h) = (f64::from(size.width), f64::from(size.height));
                let scale = f64::from(shorter) / w.min(h);
                // The shorter side is exactly `shorter`; the longer one rounds.
                let (rw, rh) = if size.width <= size.height {
                    (shorter, ((h * scale).round() as u32).max(shorter))
                } else {
                    (((w * scale).round() as u32).max(shorter), shorter)
                };
                ImageSize::new(rw, rh)
            }
        }
    }

    /// The size of the prepared tensor for an image of `size`.
    pub fn output_size(&self, size: ImageSize) -> ImageSize {
        self.size.unwrap_or_else(|| self.resized_size(size))
    }

    /// The centred crop offset (in resized pixels) for an image of `size`.
    pub fn centre_crop_offset(&self, size: ImageSize) -> CropOffset {
        let resized = self.resized_size(size);
        let out = self.output_size(size);
        CropOffset {
            x: resized.width.saturating_sub(out.width) / 2,
            y: resized.height.saturating_sub(out.height) / 2,
        }
    }
}

pub(crate) fn invalid(key: &'static str, value: &str, reason: &str) -> PreprocessError {
    PreprocessError::InvalidValue { key, value: value.to_owned(), reason: reason.to_owned() }
}

pub(crate) fn join3(v: &[f32; 3]) -> String {
    format!("{},{},{}", v[0], v[1], v[2])
}

/// Offset of the crop window in the resized image, in pixels from the top-left.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CropOffset {
    /// Columns skipped on the left.
    pub x: u32,
    /// Rows skipped at the top.
    pub y: u32,
}

/// A prepared image: a float32 tensor of shape `(3, height, width)` in channel-major (CHW)
/// layout, RGB order, normalised as `(v / 255 - mean[c]) / std[c]`. The value of channel `c`
/// at row `y`, column `x` is `data[(c * height + y) * width + x]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ChwImage {
    /// Width and height of each channel plane.
    pub size: ImageSize,
    /// `3 * height * width` values, channel planes one after the other, each row-major.
    pub data: Vec<f32>,
}

impl ChwImage {
    /// The value of channel `c` at row `y`, column `x`.
    pub fn at(&self, c: usize, y: usize, x: usize) -> f32 {
        let (w, h) = (self.size.width as usize, self.size.height as usize);
        self.data[(c * h + y) * w + x]
    }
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
    let orientation =
        decoder.orientation().unwrap_or(crate::orientation::Orientation::NoTransforms);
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

/// Prepares an image for the model: resize (and centre-crop) per the policy, normalise, CHW.
pub fn prepare(image: &RgbImage, policy: &InputPolicy) -> Result<ChwImage, PreprocessError> {
    let size = ImageSize::new(image.width(), image.height());
    prepare_at(image, policy, policy.centre_crop_offset(size))
}

/// As [`prepare`], with an explicit crop offset in resized pixels (training's random crops).
/// With `squash` the resized image is the crop, so only the offset (0, 0) fits.
///
/// The image and the output must be within the limits (module documentation). Memory: the
/// output tensor, and one temporary image of the smaller of (source columns used) x (output
/// rows) and (output columns) x (source rows), which is at most
/// `sqrt(source pixels x output pixels)`, so within the pixel limit.
pub fn prepare_at(
    image: &RgbImage,
    policy: &InputPolicy,
    offset: CropOffset,
) -> Result<ChwImage, PreprocessError> {
    policy.validate()?;
    let size = ImageSize::new(image.width(), image.height());
    if size.width == 0 || size.height == 0 {
        return Err(PreprocessError::EmptyImage { size });
    }
    check_image_size(size, "image")?;
    let resized = policy.resized_size(size);
    let out = policy.output_size(size);
    check_image_size(out, "prepared image")?;
    if u64::from(offset.x) + u64::from(out.width) > u64::from(resized.width)
        || u64::from(offset.y) + u64::from(out.height) > u64::from(resized.height)
    {
        return Err(PreprocessError::CropOutside { crop: out, x: offset.x, y: offset.y, resized });
    }
    let pixels = if resized == size && out == size {
        // Nothing to resize or crop.
        std::borrow::Cow::Borrowed(image.as_raw().as_slice())
    } else {
        // Resize-then-crop equals resizing the matching source window straight to the output:
        // the source window is the crop mapped back through the per-axis scale.
        let (left, width) = source_span(offset.x, out.width, resized.width, size.width);
        let (top, height) = source_span(offset.y, out.height, resized.height, size.height);
        std::borrow::Cow::Owned(resize_window(image, (left, top, width, height), out)?)
    };
    Ok(normalise(&pixels, out, &policy.mean, &policy.std))
}

/// The source interval (start, length) of `len` resized pixels from `start`, when `source`
/// pixels were resized to `resized`: never past the source's end, which the resizer refuses
/// (a product such as `227 * (1296 / 227)` rounds to just above 1296).
fn source_span(start: u32, len: u32, resized: u32, source: u32) -> (f64, f64) {
    let (r, s) = (f64::from(resized), f64::from(source));
    // Products first: integers below 2^53 are exact, so a span ending at `resized` ends at
    // exactly `source`.
    let a = (f64::from(start) * s / r).min(s);
    let b = ((f64::from(start) + f64::from(len)) * s / r).min(s);
    let mut width = b - a;
    while a + width > s && width > 0.0 {
        width = f64::from_bits(width.to_bits() - 1);
    }
    (a, width)
}

fn resize_window(
    image: &RgbImage,
    window: (f64, f64, f64, f64),
    out: ImageSize,
) -> Result<Vec<u8>, PreprocessError> {
    let from = ImageSize::new(image.width(), image.height());
    let fail = |reason: String| PreprocessError::Resize { from, to: out, reason };
    let (left, top, width, height) = window;
    // fast_image_resize's source view borrows mutably only for typed access: copy-free read.
    let src = fast_image_resize::images::ImageRef::new(
        image.width(),
        image.height(),
        image.as_raw(),
        PixelType::U8x3,
    )
    .map_err(|e| fail(e.to_string()))?;
    let mut dst = FirImage::new(out.width, out.height, PixelType::U8x3);
    let options = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::Bilinear));
    let mut resizer = Resizer::new();
    // For 8-bit images fast_image_resize runs the vertical pass first, through a temporary
    // image of (source columns the filter reads) x (output rows): 7 GB for a 10,000,000 x 1
    // image squashed to 227 x 227. Running the horizontal pass first instead needs
    // (output columns) x (source rows). Take the smaller; the smaller of the two is at most
    // sqrt(source pixels x output pixels).
    if temp_pixels(from, width, out).0 <= temp_pixels(from, width, out).1 {
        resizer
            .resize(&src, &mut dst, &options.crop(left, top, width, height))
            .map_err(|e| fail(e.to_string()))?;
    } else {
        let mut temp = FirImage::new(out.width, from.height, PixelType::U8x3);
        resizer
            .resize(&src, &mut temp, &options.crop(left, 0.0, width, f64::from(from.height)))
            .map_err(|e| fail(e.to_string()))?;
        resizer
            .resize(&temp, &mut dst, &options.crop(0.0, top, f64::from(out.width), height))
            .map_err(|e| fail(e.to_string()))?;
    }
    Ok(dst.into_vec())
}

/// The resizer's temporary image in pixels when resizing `width` source columns of an image of
/// `from` to `out`: (vertical pass first, as fast_image_resize does; horizontal pass first).
fn temp_pixels(from: ImageSize, width: f64, out: ImageSize) -> (f64, f64) {
    // The bilinear filter reads up to one (scaled) pixel beyond the window on each side.
    let margin = 2.0 * (width / f64::from(out.width)).max(1.0) + 2.0;
    let vertical_first = (width + margin).min(f64::from(from.width)) * f64::from(out.height);
    (vertical_first, f64::from(out.width) * f64::from(from.height))
}

fn normalise(rgb: &[u8], size: ImageSize, mean: &[f32; 3], std: &[f32; 3]) -> ChwImage {
    let plane = size.width as usize * size.height as usize;
    let mut data = vec![0.0f32; 3 * plane];
    let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * std[c]));
    let offset: [f32; 3] = std::array::from_fn(|c| -mean[c] / std[c]);
    let (r, rest) = data.split_at_mut(plane);
    let (g, b) = rest.split_at_mut(plane);
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        r[i] = f32::from(px[0]) * scale[0] + offset[0];
        g[i] = f32::from(px[1]) * scale[1] + offset[1];
        b[i] = f32::from(px[2]) * scale[2] + offset[2];
    }
    ChwImage { size, data }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma, Rgb, Rgba};
    use proptest::prelude::*;
    use proptest::test_runner::TestCaseError;

    /// A non-square test image whose red encodes x and green encodes y.
    fn gradient(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            Rgb([(x * 255 / (w - 1)) as u8, (y * 255 / (h - 1)) as u8, 77])
        })
    }

    fn identity_norm(p: InputPolicy) -> InputPolicy {
        p.with_normalisation([0.0; 3], [1.0; 3])
    }

    #[test]
    fn squash_non_square_keeps_axes() {
        // 64 wide, 32 high -> 20 wide, 10 high: a (3, W, H) mix-up would fail here.
        let img = gradient(64, 32);
        let out = prepare(&img, &identity_norm(InputPolicy::squash(20, 10))).unwrap();
        assert_eq!(out.size, ImageSize::new(20, 10));
        assert_eq!(out.data.len(), 3 * 20 * 10);
        // Red grows along x (columns), green along y (rows).
        assert!(out.at(0, 5, 19) > out.at(0, 5, 0) + 0.8);
        assert!((out.at(0, 0, 10) - out.at(0, 9, 10)).abs() < 0.02);
        assert!(out.at(1, 9, 10) > out.at(1, 0, 10) + 0.8);
        assert!((out.at(1, 5, 0) - out.at(1, 5, 19)).abs() < 0.02);
        // Blue is constant 77.
        assert!((out.at(2, 3, 7) - 77.0 / 255.0).abs() < 1e-3);
    }

    #[test]
    fn squash_tall_image_to_wide_target() {
        let img = gradient(30, 90);
        let out = prepare(&img, &identity_norm(InputPolicy::squash(48, 16))).unwrap();
        assert_eq!(out.size, ImageSize::new(48, 16));
        assert!(out.at(0, 8, 47) > 0.9 && out.at(0, 8, 0) < 0.1);
        assert!(out.at(1, 15, 24) > 0.9 && out.at(1, 0, 24) < 0.1);
    }

    #[test]
    fn shorter_crop_centre_and_offset() {
        // 200 x 100, shorter side -> 50 gives 100 x 50; crop 40 x 30 centred at (30, 10).
        let img = gradient(200, 100);
        let policy = identity_norm(InputPolicy::shorter_crop(40, 30, 50));
        assert_eq!(policy.resized_size(ImageSize::new(200, 100)), ImageSize::new(100, 50));
        assert_eq!(
            policy.centre_crop_offset(ImageSize::new(200, 100)),
            CropOffset { x: 30, y: 10 }
        );
        let centred = prepare(&img, &policy).unwrap();
        assert_eq!(centred.size, ImageSize::new(40, 30));
        // The centre crop's middle column is the image's middle: red about 0.5.
        assert!((centred.at(0, 15, 20) - 0.5).abs() < 0.03, "{}", centred.at(0, 15, 20));
        let same = prepare_at(&img, &policy, CropOffset { x: 30, y: 10 }).unwrap();
        assert_eq!(centred, same);
        // Left-most crop starts at red 0, top-most at green 0.
        let corner = prepare_at(&img, &policy, CropOffset { x: 0, y: 0 }).unwrap();
        assert!(corner.at(0, 0, 0) < 0.02 && corner.at(1, 0, 0) < 0.03);
        // The crop at x = 60 is the right edge: last column red about 1.
        let right = prepare_at(&img, &policy, CropOffset { x: 60, y: 20 }).unwrap();
        assert!(right.at(0, 29, 39) > 0.97 && right.at(1, 29, 39) > 0.97);
        let err = prepare_at(&img, &policy, CropOffset { x: 61, y: 0 }).unwrap_err();
        assert!(matches!(err, PreprocessError::CropOutside { .. }), "{err}");
    }

    #[test]
    fn shorter_crop_equals_resize_then_crop() {
        // Resizing the window directly must match resizing fully then cropping (up to rounding).
        let img = gradient(120, 80);
        let policy = identity_norm(InputPolicy::shorter_crop(32, 40, 40));
        let direct = prepare_at(&img, &policy, CropOffset { x: 10, y: 0 }).unwrap();
        let full_policy = identity_norm(InputPolicy::squash(60, 40));
        let full = prepare(&img, &full_policy).unwrap();
        for c in 0..3 {
            for y in 1..39 {
                for x in 1..31 {
                    let d = (direct.at(c, y, x) - full.at(c, y, x + 10)).abs();
                    assert!(d < 0.02, "c{c} y{y} x{x}: {d}");
                }
            }
        }
    }

    #[test]
    fn squash_rejects_nonzero_offset() {
        let img = gradient(50, 40);
        let err =
            prepare_at(&img, &InputPolicy::squash(20, 20), CropOffset { x: 1, y: 0 }).unwrap_err();
        assert!(matches!(err, PreprocessError::CropOutside { .. }));
    }

    #[test]
    fn normalisation_matches_formula() {
        let img = RgbImage::from_pixel(7, 5, Rgb([255, 0, 128]));
        let policy = InputPolicy { size: None, ..InputPolicy::default() };
        let out = prepare(&img, &policy).unwrap();
        assert_eq!(out.size, ImageSize::new(7, 5));
        let expect = |v: f32, c: usize| (v / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        assert!((out.at(0, 4, 6) - expect(255.0, 0)).abs() < 1e-5);
        assert!((out.at(1, 0, 0) - expect(0.0, 1)).abs() < 1e-5);
        assert!((out.at(2, 2, 3) - expect(128.0, 2)).abs() < 1e-5);
    }

    #[test]
    fn downscaling_is_antialiased() {
        // A one-pixel checkerboard averages to mid-grey, not to aliasing stripes.
        let img =
            RgbImage::from_fn(
                100,
                60,
                |x, y| if (x + y) % 2 == 0 { Rgb([255; 3]) } else { Rgb([0; 3]) },
            );
        let out = prepare(&img, &identity_norm(InputPolicy::squash(10, 6))).unwrap();
        for v in &out.data {
            assert!((v - 0.5).abs() < 0.05, "{v}");
        }
    }

    #[test]
    fn decodes_gray_rgba_and_16_bit_png() {
        let dir = tempfile::tempdir().unwrap();
        let gray: ImageBuffer<Luma<u8>, Vec<u8>> = ImageBuffer::from_pixel(6, 4, Luma([100]));
        let p = dir.path().join("gray.png");
        gray.save(&p).unwrap();
        let rgb = load_rgb(&p).unwrap();
        assert_eq!((rgb.width(), rgb.height()), (6, 4));
        assert_eq!(rgb.get_pixel(5, 3).0, [100, 100, 100]);

        let rgba: ImageBuffer<Rgba<u8>, Vec<u8>> =
            ImageBuffer::from_pixel(3, 5, Rgba([10, 20, 30, 40]));
        let p = dir.path().join("rgba.png");
        rgba.save(&p).unwrap();
        assert_eq!(load_rgb(&p).unwrap().get_pixel(2, 4).0, [10, 20, 30]);

        let deep: ImageBuffer<Rgb<u16>, Vec<u16>> =
            ImageBuffer::from_pixel(4, 2, Rgb([65535, 0, 32896]));
        let p = dir.path().join("deep.png");
        deep.save(&p).unwrap();
        assert_eq!(load_rgb(&p).unwrap().get_pixel(3, 1).0, [255, 0, 128]);

        let jpg = dir.path().join("gray.jpg");
        gray.save(&jpg).unwrap();
        let decoded = load_rgb(&jpg).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (6, 4));
        assert!(decoded.get_pixel(0, 0).0.iter().all(|&v| v.abs_diff(100) <= 2));
    }

    #[test]
    fn sizes_whose_window_rounds_past_the_edge_resize() {
        // 1296 / 227 * 227 = 1296.0000000000002: the resizer refused such windows.
        let img = gradient(1296, 968);
        for (w, h) in [(1296, 968), (968, 1296)] {
            let img = if w == 1296 { img.clone() } else { gradient(w, h) };
            let out = prepare(&img, &InputPolicy::squash(227, 227)).unwrap();
            assert_eq!(out.size, ImageSize::new(227, 227));
        }
        assert_eq!(source_span(0, 227, 227, 1296), (0.0, 1296.0));
    }

    fn check_prepares(w: u32, h: u32, policy: &InputPolicy) -> Result<(), TestCaseError> {
        // A flat image: the crop arithmetic is what is tested, not the pixels.
        let img = RgbImage::from_pixel(w, h, Rgb([9, 99, 199]));
        let size = ImageSize::new(w, h);
        let resized = policy.resized_size(size);
        let out = policy.output_size(size);
        let last = CropOffset { x: resized.width - out.width, y: resized.height - out.height };
        for offset in [policy.centre_crop_offset(size), CropOffset::default(), last] {
            let prepared = prepare_at(&img, policy, offset)
                .map_err(|e| TestCaseError::fail(format!("{w}x{h} at {offset:?}: {e}")))?;
            prop_assert_eq!(prepared.size, out);
            let expect = (99.0 / 255.0 - IMAGENET_MEAN[1]) / IMAGENET_STD[1];
            prop_assert!((prepared.at(1, 0, 0) - expect).abs() < 0.02);
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn every_size_prepares_with_both_policies(w in 100u32..4000, h in 100u32..4000) {
            check_prepares(w, h, &InputPolicy::squash(227, 227))?;
            check_prepares(w, h, &InputPolicy::shorter_crop(224, 224, 256))?;
        }
    }

    #[test]
    fn resizer_memory_is_bounded_by_the_smaller_pass_order() {
        // 10,000,000 x 1 squashed to 227 x 227: vertical-first needs 2.27e9 pixels (7 GB).
        let (from, out) = (ImageSize::new(10_000_000, 1), ImageSize::new(227, 227));
        let (vertical, horizontal) = temp_pixels(from, 1e7, out);
        assert!(vertical > 2e9 && horizontal < 300.0, "{vertical} {horizontal}");
        // Whatever the shapes, the smaller is at most sqrt(source x output) pixels.
        for (fw, fh, ow, oh) in [
            (65_535, 1, 227, 227),
            (1, 65_535, 227, 227),
            (65_535, 1500, 227, 65_535),
            (4000, 3000, 227, 227),
        ] {
            let (v, hz) =
                temp_pixels(ImageSize::new(fw, fh), f64::from(fw), ImageSize::new(ow, oh));
            let bound = (f64::from(fw) * f64::from(fh) * f64::from(ow) * f64::from(oh)).sqrt();
            assert!(v.min(hz) <= bound * 1.1 + 1000.0, "{fw}x{fh} -> {ow}x{oh}: {v} {hz}");
        }
        // A wide image takes the horizontal-first path and gives the pixels of
        // fast_image_resize's single call (up to the rounding of the intermediate image).
        for img in [gradient(3000, 20), gradient(20, 3000)] {
            let from = ImageSize::new(img.width(), img.height());
            let out = ImageSize::new(60, 50);
            let (v, hz) = temp_pixels(from, f64::from(from.width), out);
            assert_eq!(v > hz, from.width == 3000);
            let window = (0.0, 0.0, f64::from(from.width), f64::from(from.height));
            let ours = resize_window(&img, window, out).unwrap();
            let src = fast_image_resize::images::ImageRef::new(
                from.width,
                from.height,
                img.as_raw(),
                PixelType::U8x3,
            )
            .unwrap();
            let mut single = FirImage::new(out.width, out.height, PixelType::U8x3);
            let options =
                ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::Bilinear));
            Resizer::new().resize(&src, &mut single, &options).unwrap();
            for (i, (a, b)) in ours.iter().zip(single.buffer()).enumerate() {
                assert!(a.abs_diff(*b) <= 1, "{from}: byte {i}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn sizes_beyond_the_limits_are_errors() {
        let tall = RgbImage::new(1, MAX_IMAGE_SIDE + 1);
        let err = prepare(&tall, &InputPolicy::squash(8, 8)).unwrap_err();
        assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
        assert!(err.to_string().contains(MAX_IMAGE_PIXELS_ENV), "{err}");
        let err = InputPolicy::squash(100_000, 100_000).validate().unwrap_err();
        assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
        assert!(InputPolicy::squash(20_000, 10_000).validate().is_err(), "2e8 pixels");
        assert!(InputPolicy::shorter_crop(8, 8, 70_000).validate().is_err());
        let err = rgb_from_interleaved(ImageSize::new(100_000_000, 1), 1, &[]).unwrap_err();
        assert!(matches!(err, PreprocessError::BufferSize { .. }), "{err}");
        let big = vec![0u8; 70_000];
        let err = rgb_from_interleaved(ImageSize::new(70_000, 1), 1, &big).unwrap_err();
        assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
    }

    /// A PNG of `width` x 1 black pixels, written row by row (small: it compresses well).
    fn wide_png(path: &Path, width: u32) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let encoder = image::codecs::png::PngEncoder::new_with_quality(
            file,
            image::codecs::png::CompressionType::Best,
            image::codecs::png::FilterType::NoFilter,
        );
        use image::ImageEncoder;
        encoder
            .write_image(&vec![0u8; width as usize], width, 1, image::ExtendedColorType::L8)
            .unwrap();
    }

    #[test]
    fn huge_images_fail_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("wide.png");
        wide_png(&p, 10_000_000);
        assert!(std::fs::metadata(&p).unwrap().len() < 100_000, "a small file");
        let err = load_rgb(&p).unwrap_err();
        assert!(matches!(err, PreprocessError::TooLarge { .. }), "{err}");
        assert!(
            err.to_string().contains("wide.png") && err.to_string().contains("10000000x1"),
            "{err}"
        );
    }

    #[cfg(unix)]
    #[test]
    fn endless_input_is_not_an_image() {
        let err = load_rgb(Path::new("/dev/zero")).unwrap_err();
        assert!(matches!(err, PreprocessError::UnknownFormat { .. }), "{err}");
        assert!(err.to_string().contains("00 00 00"), "{err}");
        let err = load_rgb(Path::new("/")).unwrap_err();
        assert!(matches!(err, PreprocessError::Read { .. }), "{err}");
    }

    /// The real DTU image of the repository, as PNG and as a 95 % JPEG.
    fn real_files() -> Vec<(&'static str, Vec<u8>)> {
        let png_path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example/dtu_scan24_000.png");
        let png = std::fs::read(&png_path).unwrap();
        let rgb = decode_rgb(&png).unwrap();
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&rgb)
            .unwrap();
        let mut small_jpeg = Vec::new();
        let small = image::imageops::resize(&rgb, 120, 90, image::imageops::FilterType::Triangle);
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut small_jpeg, 60)
            .encode_image(&small)
            .unwrap();
        vec![("PNG", png), ("JPEG", jpeg), ("JPEG", small_jpeg)]
    }

    #[test]
    fn truncated_files_are_errors_at_every_cut() {
        for (format, bytes) in real_files() {
            let whole = decode_rgb(&bytes).unwrap();
            let n = bytes.len();
            // Cuts inside headers, early and late image data, and just before the end marker.
            for cut in [20, 200, 700, n / 3, n / 2, n - 100, n - 13, n - 2, n - 1] {
                let err = decode_rgb(&bytes[..cut]).unwrap_err();
                assert!(
                    matches!(
                        err,
                        PreprocessError::Truncated { .. } | PreprocessError::Decode { .. }
                    ),
                    "{format} cut at {cut} of {n}: {err}"
                );
            }
            // Bytes after the end marker are allowed (cameras append data there).
            let mut trailing = bytes.clone();
            trailing.extend_from_slice(b"trailer");
            assert_eq!(decode_rgb(&trailing).unwrap(), whole, "{format}");
            // Through a file, the error names it.
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("cut.img");
            std::fs::write(&p, &bytes[..n / 2]).unwrap();
            let err = load_rgb(&p).unwrap_err();
            assert!(
                err.to_string().contains("cut.img") && err.to_string().contains("truncated"),
                "{err}"
            );
            assert!(err.to_string().contains(format), "{err}");
        }
    }

    #[test]
    fn unreadable_files_are_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.jpg");
        assert!(matches!(load_rgb(&missing), Err(PreprocessError::Read { .. })));
        let junk = dir.path().join("junk.jpg");
        std::fs::write(&junk, b"not an image at all").unwrap();
        let err = load_rgb(&junk).unwrap_err();
        assert!(matches!(err, PreprocessError::UnknownFormat { .. }), "{err}");
        assert!(err.to_string().contains("junk.jpg"));
    }

    #[test]
    fn interleaved_buffers() {
        let size = ImageSize::new(3, 2);
        let gray = rgb_from_interleaved(size, 1, &[1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(gray.get_pixel(2, 1).0, [6, 6, 6]);
        let rgba: Vec<u8> = (0..24).collect();
        assert_eq!(rgb_from_interleaved(size, 4, &rgba).unwrap().get_pixel(1, 0).0, [4, 5, 6]);
        assert!(matches!(
            rgb_from_interleaved(size, 3, &[0; 17]),
            Err(PreprocessError::BufferSize { .. })
        ));
        assert!(rgb_from_interleaved(size, 2, &[0; 12]).is_err());
    }
}
