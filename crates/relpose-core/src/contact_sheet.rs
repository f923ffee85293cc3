//! The worst pairs of an evaluation as one picture (`worst.png` of `relpose eval`): a row a
//! pair, largest pose error max(ROE, RTE) first, each with both images as thumbnails side by
//! side and a caption: its rank, images, ROE and RTE, then the lines of [`crate::draw`]'s
//! caption (method, source, confidence, pose). An image that cannot be read is a grey box
//! that says so. Every row is [`ROW_HEIGHT`] pixels high and the sheet [`WIDTH`] wide.

use std::path::Path;

use image::imageops;
use image::{Rgb, RgbImage};
use plotters::prelude::*;
use rayon::prelude::*;

use crate::draw::{self, DrawError};
use crate::pipeline::{Estimate, resolve_image};
use crate::plot::{FONT_NAME, register_font};
use crate::records::EstimateRecord;

/// The box a thumbnail fits in (width, height), pixels; smaller images are kept as they are.
pub const THUMBNAIL: (u32, u32) = (360, 128);
/// Space around and between the thumbnails, pixels.
const MARGIN: u32 = 8;
/// Caption font size and line height, pixels.
const FONT_SIZE: u32 = 14;
const LINE: u32 = 18;
/// Caption lines a row.
const LINES: u32 = 3;
/// The height of a row, pixels.
pub const ROW_HEIGHT: u32 = MARGIN + THUMBNAIL.1 + 4 + LINES * LINE + 6;
const _: () = assert!(ROW_HEIGHT <= 200, "a row is at most 200 pixels high");
/// The width of the sheet, pixels: two thumbnail boxes and their margins.
pub const WIDTH: u32 = 3 * MARGIN + 2 * THUMBNAIL.0;
/// The box drawn for an image that could not be read.
const MISSING: (u32, u32) = (192, 128);
/// The longest image name in a caption, characters (longer ones keep their end).
const MAX_NAME: usize = 40;

/// One row of the sheet: a record and its two images, or why each cannot be shown.
#[derive(Debug, Clone)]
pub struct SheetRow {
    /// The pair's estimate record.
    pub record: EstimateRecord,
    /// Thumbnails of images a and b (at most [`THUMBNAIL`]), or why one could not be read.
    pub images: [Result<RgbImage, String>; 2],
}

impl SheetRow {
    /// The row of `record`, its images read (EXIF orientation applied, as everywhere) from
    /// the paths it names, relative ones under `images_dir`, and made thumbnails.
    pub fn load(record: &EstimateRecord, images_dir: &Path) -> Self {
        let image = |name: &Option<String>| {
            let name = name.as_deref().ok_or_else(|| "the record names no image".to_owned())?;
            let rgb = crate::preprocess::load_rgb(&resolve_image(images_dir, name))
                .map_err(|e| e.to_string())?;
            Ok(thumbnail(&rgb))
        };
        let (a, b) = rayon::join(|| image(&record.image_a), || image(&record.image_b));
        Self { record: record.clone(), images: [a, b] }
    }
}

/// The `n` records of `records` with the largest pose error max(ROE, RTE) (failures 180),
/// largest first, ties in list order; records without ground truth are not ranked.
pub fn worst(records: &[EstimateRecord], n: usize) -> Vec<&EstimateRecord> {
    let mut ranked: Vec<(f64, &EstimateRecord)> =
        records.iter().filter_map(|r| Some((crate::evaluate::pose_error(r)?, r))).collect();
    // Stable: equal errors keep their order.
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
    ranked.into_iter().take(n).map(|(_, r)| r).collect()
}

/// [`SheetRow::load`] for each of `records`, in parallel.
pub fn load_rows(records: &[&EstimateRecord], images_dir: &Path) -> Vec<SheetRow> {
    records.par_iter().map(|r| SheetRow::load(r, images_dir)).collect()
}

/// `image` scaled to fit in [`THUMBNAIL`], keeping its aspect; never enlarged.
pub fn thumbnail(image: &RgbImage) -> RgbImage {
    let (w, h) = image.dimensions();
    let scale = (f64::from(THUMBNAIL.0) / f64::from(w.max(1)))
        .min(f64::from(THUMBNAIL.1) / f64::from(h.max(1)))
        .min(1.0);
    if scale >= 1.0 {
        return image.clone();
    }
    let size = |v: u32| ((f64::from(v) * scale).round() as u32).max(1);
    imageops::thumbnail(image, size(w), size(h))
}

/// `name`'s file name, its end kept when it is longer than [`MAX_NAME`] characters.
fn short_name(name: &str) -> String {
    let file = Path::new(name).file_name().map_or_else(|| name.into(), |f| f.to_string_lossy());
    let count = file.chars().count();
    if count <= MAX_NAME {
        return file.into_owned();
    }
    let tail: String = file.chars().skip(count - (MAX_NAME - 3)).collect();
    format!("...{tail}")
}

/// The first caption line of a row: rank, images, errors, images that could not be read.
fn headline(rank: usize, row: &SheetRow) -> String {
    let r = &row.record;
    let name = |image: &Option<String>, id: &Option<String>| {
        image.as_deref().map(short_name).or_else(|| id.clone()).unwrap_or_else(|| "?".into())
    };
    let degrees = |e: Option<f64>| e.map_or_else(|| "-".to_owned(), |e| format!("{e:.2} deg"));
    let mut line = format!(
        "#{rank}  {} | {}  ROE {}  RTE {}",
        name(&r.image_a, &r.id_a),
        name(&r.image_b, &r.id_b),
        degrees(r.roe_or_failure()),
        degrees(r.rte_or_failure())
    );
    for (which, image) in ["a", "b"].iter().zip(&row.images) {
        if image.is_err() {
            line += &format!(" | image {which} could not be read");
        }
    }
    line
}

/// The sheet of `rows`, in order (the first is ranked 1).
pub fn render(rows: &[SheetRow]) -> Result<RgbImage, DrawError> {
    if rows.is_empty() {
        return Err(DrawError::NoPairs);
    }
    register_font()?;
    let height = ROW_HEIGHT
        .checked_mul(u32::try_from(rows.len()).unwrap_or(u32::MAX))
        .ok_or_else(|| DrawError::Draw { reason: format!("{} rows are too many", rows.len()) })?;
    let mut canvas = RgbImage::from_pixel(WIDTH, height, Rgb([255, 255, 255]));
    let missing = RgbImage::from_pixel(MISSING.0, MISSING.1, Rgb([225, 225, 225]));
    let mut boxes: Vec<(i32, i32)> = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        let top = i as u32 * ROW_HEIGHT + MARGIN;
        let mut x = MARGIN;
        for image in &row.images {
            let shown = image.as_ref().unwrap_or(&missing);
            imageops::replace(&mut canvas, shown, i64::from(x), i64::from(top));
            if image.is_err() {
                boxes.push((x as i32, top as i32));
            }
            x += shown.width() + MARGIN;
        }
    }
    let (w, h) = canvas.dimensions();
    let mut buffer = canvas.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        draw_text(&root, rows, &boxes).map_err(|reason| DrawError::Draw { reason })?;
    }
    RgbImage::from_raw(w, h, buffer)
        .ok_or_else(|| DrawError::Draw { reason: "the bitmap changed size".into() })
}

/// The captions, the rules between rows and the text of the boxes of unreadable images.
fn draw_text<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    rows: &[SheetRow],
    missing_boxes: &[(i32, i32)],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let font = (FONT_NAME, FONT_SIZE).into_font().color(&BLACK);
    for (i, row) in rows.iter().enumerate() {
        let top = (i as u32 * ROW_HEIGHT) as i32;
        if i > 0 {
            let rule = vec![(0, top), (WIDTH as i32, top)];
            root.draw(&PathElement::new(rule, RGBColor(200, 200, 200))).map_err(err)?;
        }
        let estimate = Estimate::from_record(row.record.clone());
        let [method, pose] = draw::caption(&estimate);
        let first = (MARGIN + THUMBNAIL.1 + 4) as i32;
        for (k, line) in [headline(i + 1, row), method, pose].into_iter().enumerate() {
            let y = top + first + k as i32 * LINE as i32;
            root.draw(&Text::new(line, (MARGIN as i32, y), font.clone())).map_err(err)?;
        }
    }
    for &(x, y) in missing_boxes {
        let at = (x + 8, y + (MISSING.1 / 2) as i32 - 8);
        root.draw(&Text::new("could not be read", at, font.clone())).map_err(err)?;
    }
    root.present().map_err(err)
}

/// The sheet of `rows` as PNG file bytes.
pub fn render_png(rows: &[SheetRow]) -> Result<Vec<u8>, DrawError> {
    draw::encode_png(&render(rows)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::RelativePose;
    use crate::records::PairRecord;

    fn record(k: usize, angle_deg: Option<f64>) -> EstimateRecord {
        let pair = PairRecord {
            image_a: Some(format!("images/{k:03}.png")),
            image_b: Some(format!("images/{:03}.png", k + 1)),
            q: Some([1.0, 0.0, 0.0, 0.0]),
            t: Some([0.0, 0.0, 1.0]),
            ..PairRecord::default()
        };
        let pose = angle_deg.map(|a| {
            let h = a.to_radians() / 2.0;
            RelativePose::from_raw([h.cos(), 0.0, h.sin(), 0.0], [0.0, 0.0, 1.0]).unwrap()
        });
        EstimateRecord::new("m", &pair, pose.as_ref(), 1.0)
    }

    #[test]
    fn the_worst_come_first_failures_at_180_and_ties_in_order() {
        let mut records =
            vec![record(0, Some(3.0)), record(1, None), record(2, Some(40.0)), record(3, None)];
        // A record without ground truth is not ranked.
        records.push(EstimateRecord::new("m", &PairRecord::default(), None, 1.0));
        let worst = worst(&records, 3);
        let names: Vec<_> = worst.iter().map(|r| r.image_a.clone().unwrap()).collect();
        assert_eq!(names, ["images/001.png", "images/003.png", "images/002.png"]);
        assert_eq!(super::worst(&records, 10).len(), 4);
        assert!(super::worst(&records, 0).is_empty());
    }

    #[test]
    fn thumbnails_fit_their_box_and_small_images_are_kept() {
        assert_eq!(thumbnail(&RgbImage::new(1600, 1200)).dimensions(), (171, 128));
        assert_eq!(thumbnail(&RgbImage::new(4000, 100)).dimensions(), (360, 9));
        assert_eq!(thumbnail(&RgbImage::new(50, 40)).dimensions(), (50, 40));
        assert_eq!(short_name("/data/scan24/rect_001_max.png"), "rect_001_max.png");
        let long = format!("{}.png", "x".repeat(60));
        assert!(short_name(&long).starts_with("...") && short_name(&long).chars().count() == 40);
    }

    #[test]
    fn rows_show_the_images_and_unreadable_ones_say_so() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("images")).unwrap();
        RgbImage::from_pixel(300, 200, Rgb([10, 200, 10]))
            .save(dir.path().join("images/000.png"))
            .unwrap();
        std::fs::write(dir.path().join("images/001.png"), b"broken").unwrap();
        let records = [record(0, Some(12.0)), record(5, None)];
        let rows = load_rows(&records.iter().collect::<Vec<_>>(), dir.path());
        assert_eq!(rows[0].images[0].as_ref().unwrap().dimensions(), (192, 128));
        assert!(rows[0].images[1].as_ref().unwrap_err().contains("001.png"));
        assert!(rows[1].images[0].as_ref().unwrap_err().contains("005.png"));
        let line = headline(1, &rows[0]);
        assert!(line.starts_with("#1  000.png | 001.png  ROE 12.00 deg  RTE 0.00 deg"), "{line}");
        assert!(line.ends_with("image b could not be read"), "{line}");
        assert!(headline(2, &rows[1]).contains("ROE 180.00 deg  RTE 180.00 deg"));
        let sheet = render(&rows).unwrap();
        assert_eq!(sheet.dimensions(), (WIDTH, 2 * ROW_HEIGHT));
        // The readable image, the grey box of the unreadable one, dark caption text.
        assert_eq!(sheet.get_pixel(MARGIN + 2, MARGIN + 2), &Rgb([10, 200, 10]));
        let b_box = sheet.get_pixel(2 * MARGIN + 192 + 2, MARGIN + 2);
        assert_eq!(b_box, &Rgb([225, 225, 225]));
        let caption = (MARGIN + THUMBNAIL.1 + 4)..ROW_HEIGHT;
        let dark = (0..WIDTH)
            .flat_map(|x| caption.clone().map(move |y| (x, y)))
            .filter(|&(x, y)| sheet.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count();
        assert!(dark > 200, "caption text drawn: {dark} dark pixels");
        let png = render_png(&rows).unwrap();
        let back = image::load_from_memory(&png).unwrap();
        assert_eq!((back.width(), back.height()), (WIDTH, 2 * ROW_HEIGHT));
        assert!(matches!(render(&[]), Err(DrawError::NoPairs)));
    }
}
