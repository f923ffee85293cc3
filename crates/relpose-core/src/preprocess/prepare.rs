//! Preparing an image for the model: resizing (and cropping) per the policy, then normalising
//! into a CHW float tensor ([`ChwImage`]).

use fast_image_resize::images::Image as FirImage;
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};

use super::{CropOffset, InputPolicy, PreprocessError, RgbImage, check_image_size};
use crate::camera::ImageSize;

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
pub(super) fn source_span(start: u32, len: u32, resized: u32, source: u32) -> (f64, f64) {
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

pub(super) fn resize_window(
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
pub(super) fn temp_pixels(from: ImageSize, width: f64, out: ImageSize) -> (f64, f64) {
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
