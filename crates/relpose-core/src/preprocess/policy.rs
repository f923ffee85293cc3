//! A model's input policy ([`InputPolicy`]): its size, resize mode and normalisation, and
//! where the crop window lies in the resized image.

use super::{IMAGENET_MEAN, IMAGENET_STD, MAX_IMAGE_SIDE, PreprocessError, check_image_size};
use crate::camera::ImageSize;

/// Metadata key of the shorter side for `shorter-crop`.
pub const KEY_RESIZE_SHORTER: &str = "relpose.resize_shorter";
/// Metadata key of the per-channel mean.
pub const KEY_MEAN: &str = "relpose.mean";
/// Metadata key of the per-channel standard deviation.
pub const KEY_STD: &str = "relpose.std";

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
