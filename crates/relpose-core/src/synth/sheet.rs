//! Contact sheets: a grid of sample pairs (A left of B), for people to see the data.

use image::{Rgb, RgbImage};

use super::PairSample;

/// A grid of `columns` pairs per row; each pair is its two images side by side with a thin
/// gap, pairs are separated by a wider white margin.
pub fn contact_sheet(samples: &[PairSample], columns: usize) -> RgbImage {
    let columns = columns.max(1);
    let Some(first) = samples.first() else { return RgbImage::new(1, 1) };
    let (w, h) = first.image_a.dimensions();
    let gap = 2;
    let margin = 8;
    let cell_w = 2 * w + gap;
    let rows = samples.len().div_ceil(columns) as u32;
    let cols = columns.min(samples.len()) as u32;
    let width = cols * cell_w + (cols + 1) * margin;
    let height = rows * h + (rows + 1) * margin;
    let mut sheet = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    for (i, s) in samples.iter().enumerate() {
        let (r, c) = ((i / columns) as u32, (i % columns) as u32);
        let x0 = margin + c * (cell_w + margin);
        let y0 = margin + r * (h + margin);
        for (dx, img) in [(0, &s.image_a), (w + gap, &s.image_b)] {
            for (x, y, p) in img.enumerate_pixels() {
                if x < w && y < h {
                    sheet.put_pixel(x0 + dx + x, y0 + y, *p);
                }
            }
        }
    }
    sheet
}
