//! What a camera and its file format do to a photograph, applied to rendered views when
//! [`super::SynthConfig::photo_effects`] is on: lens vignetting, defocus or motion blur and
//! JPEG compression. Each view draws its own, from its own random stream, so turning the
//! effects on changes no other random choice of a sample.

use std::io::Cursor;

use image::codecs::jpeg::JpegEncoder;
use image::{ImageFormat, RgbImage};

use crate::rng::Rng;

/// The effects of one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotoEffects {
    /// Brightness lost at the image corners (0: none), falling off with the squared radius.
    pub vignette: f32,
    /// Gaussian blur sigma in pixels of the output image (0: sharp).
    pub blur_sigma: f32,
    /// JPEG quality the view is compressed at (`None`: not compressed).
    pub jpeg_quality: Option<u8>,
}

impl PhotoEffects {
    /// Draws the effects of one view: vignetting of 0-45 % at the corners on 70 % of views,
    /// blur of 0.3-1.5 pixels on 40 %, JPEG at quality 35-95 on 70 %.
    pub fn draw(rng: &mut Rng) -> Self {
        let vignette = if rng.chance(0.7) { rng.range(0.0, 0.45) as f32 } else { 0.0 };
        let blur_sigma = if rng.chance(0.4) { rng.range(0.3, 1.5) as f32 } else { 0.0 };
        let jpeg_quality = rng.chance(0.7).then(|| 35 + rng.below(61) as u8);
        Self { vignette, blur_sigma, jpeg_quality }
    }

    /// The view with these effects (vignetting, then blur, then compression).
    pub fn apply(&self, image: RgbImage) -> RgbImage {
        let mut image = image;
        if self.vignette > 0.0 {
            vignette(&mut image, self.vignette);
        }
        if self.blur_sigma > 0.0 {
            image = image::imageops::blur(&image, self.blur_sigma);
        }
        match self.jpeg_quality {
            Some(q) => jpeg_round_trip(&image, q).unwrap_or(image),
            None => image,
        }
    }
}

/// Darkens towards the corners: gain `1 - strength * (r / r_corner)^2`.
fn vignette(image: &mut RgbImage, strength: f32) {
    let (w, h) = (image.width() as f32, image.height() as f32);
    let (cx, cy) = (0.5 * w, 0.5 * h);
    let corner = cx * cx + cy * cy;
    for (x, y, p) in image.enumerate_pixels_mut() {
        let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
        let gain = 1.0 - strength * (dx * dx + dy * dy) / corner;
        for c in &mut p.0 {
            *c = (f32::from(*c) * gain).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// The image encoded as JPEG at `quality` and decoded again (`None` if the codec fails).
fn jpeg_round_trip(image: &RgbImage, quality: u8) -> Option<RgbImage> {
    let mut bytes = Vec::new();
    JpegEncoder::new_with_quality(&mut bytes, quality).encode_image(image).ok()?;
    let decoded = image::load(Cursor::new(bytes), ImageFormat::Jpeg).ok()?;
    Some(decoded.to_rgb8())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let v = if (x / 4 + y / 4) % 2 == 0 { 200 } else { 40 };
            image::Rgb([v, v, v])
        })
    }

    #[test]
    fn each_effect_does_what_it_says() {
        let base = checker(64, 48);
        let none = PhotoEffects { vignette: 0.0, blur_sigma: 0.0, jpeg_quality: None };
        assert_eq!(none.apply(base.clone()), base);
        // vignetting: the centre as it was, the corners darker by the strength
        let v = PhotoEffects { vignette: 0.4, ..none }.apply(base.clone());
        let centre = |i: &RgbImage| i.get_pixel(32, 24).0[0];
        assert!(centre(&v).abs_diff(centre(&base)) <= 1);
        let (c0, c1) = (f32::from(base.get_pixel(0, 0).0[0]), f32::from(v.get_pixel(0, 0).0[0]));
        assert!((c1 / c0 - 0.6).abs() < 0.05, "{c0} {c1}");
        // blur: the checker's contrast drops, its mean stays
        let b = PhotoEffects { blur_sigma: 1.5, ..none }.apply(base.clone());
        // (mean step between horizontal neighbours: the fine detail)
        let detail = |i: &RgbImage| {
            let mut sum = 0.0;
            for y in 0..i.height() {
                for x in 1..i.width() {
                    sum += f64::from(i.get_pixel(x, y).0[0].abs_diff(i.get_pixel(x - 1, y).0[0]));
                }
            }
            sum / f64::from((i.width() - 1) * i.height())
        };
        assert!(detail(&b) < 0.7 * detail(&base), "{} {}", detail(&b), detail(&base));
        let mean = |i: &RgbImage| i.pixels().map(|p| f64::from(p.0[0])).sum::<f64>() / 3072.0;
        assert!((mean(&b) - mean(&base)).abs() < 3.0);
        // JPEG: close to the original, not equal, the same size
        let j = PhotoEffects { jpeg_quality: Some(40), ..none }.apply(base.clone());
        assert_eq!(j.dimensions(), base.dimensions());
        assert_ne!(j, base);
        assert!((mean(&j) - mean(&base)).abs() < 3.0);
    }

    #[test]
    fn draws_stay_in_their_ranges_and_are_deterministic() {
        let mut rng = Rng::new(3, 9);
        let draws: Vec<PhotoEffects> = (0..400).map(|_| PhotoEffects::draw(&mut rng)).collect();
        assert!(draws.iter().all(|e| (0.0..=0.45).contains(&e.vignette)));
        assert!(draws.iter().all(|e| e.blur_sigma == 0.0 || (0.3..=1.5).contains(&e.blur_sigma)));
        assert!(draws.iter().all(|e| e.jpeg_quality.is_none_or(|q| (35..=95).contains(&q))));
        let jpeg = draws.iter().filter(|e| e.jpeg_quality.is_some()).count();
        assert!((230..330).contains(&jpeg), "{jpeg}");
        let mut again = Rng::new(3, 9);
        assert_eq!(PhotoEffects::draw(&mut again), draws[0]);
    }
}
