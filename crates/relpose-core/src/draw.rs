//! Pictures of an estimate (`relpose infer a b --draw matches.png`, Python's
//! `PoseEstimate.draw`): the two images side by side at one height, the inlier matches as
//! lines coloured by their score (red 0, yellow 0.5, green 1), a few epipolar lines of the
//! pose in the second image, and a caption with the method, source, pose and confidence.
//!
//! Drawn with plotters on the composed bitmap and the plots' embedded font ([`crate::plot`]).

use std::path::{Path, PathBuf};

use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};
use nalgebra::{Matrix3, Vector3};
use plotters::prelude::*;

use crate::pipeline::{Correspondences, Estimate};
use crate::plot::{FONT_NAME, PlotError, register_font};
use crate::pose::RelativePose;

/// Why a picture could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DrawError {
    /// The embedded font could not be registered.
    #[error(transparent)]
    Font(#[from] PlotError),
    /// An option is out of range.
    #[error("drawing option {name} = {value} {why}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// Its value.
        value: u64,
        /// What it must be.
        why: &'static str,
    },
    /// The matches lie outside an image: not the images the estimate was made from.
    #[error(
        "image {which} ({width}x{height}) does not hold the estimate's matches (one at \
         ({x:.0}, {y:.0})): give the images the estimate was made from"
    )]
    NotTheImages {
        /// `a` or `b`.
        which: &'static str,
        /// The image's width.
        width: u32,
        /// The image's height.
        height: u32,
        /// The match outside it.
        x: f64,
        /// The match outside it.
        y: f64,
    },
    /// The picture's path names no PNG file.
    #[error("{path}: the picture is written as PNG; give a path ending in .png")]
    NotPng {
        /// The path.
        path: PathBuf,
    },
    /// A contact sheet of no pairs ([`crate::contact_sheet`]).
    #[error("no pairs to draw")]
    NoPairs,
    /// Drawing failed.
    #[error("drawing the picture: {reason}")]
    Draw {
        /// What plotters said.
        reason: String,
    },
    /// Encoding the PNG failed.
    #[error("encoding the picture as PNG: {source}")]
    Encode {
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// Writing the file failed.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// What a picture shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DrawOptions {
    /// The height both images are scaled to (at most their own: never enlarged), pixels.
    pub height: u32,
    /// At most this many inlier matches are drawn (evenly spread over the list).
    pub max_matches: usize,
    /// Epipolar lines drawn in the second image (of inliers spread over the list; needs the
    /// K the pose was solved with).
    pub epipolar_lines: usize,
}

impl Default for DrawOptions {
    fn default() -> Self {
        Self { height: 600, max_matches: 250, epipolar_lines: 6 }
    }
}

impl DrawOptions {
    /// Checks the options: a height of 32 to 8192 pixels.
    pub fn check(&self) -> Result<(), DrawError> {
        if !(32..=8192).contains(&self.height) {
            return Err(DrawError::InvalidOption {
                name: "height",
                value: u64::from(self.height),
                why: "must be 32 to 8192 pixels",
            });
        }
        Ok(())
    }
}

/// Space between the images, pixels.
const GAP: u32 = 8;
/// Height of the caption band under the images, pixels.
const CAPTION: u32 = 52;
/// Caption font size, pixels.
const FONT_SIZE: u32 = 17;

/// The colour of a match of score `s` (clamped to [0, 1]): red, yellow, green.
pub fn score_colour(s: f32) -> RGBColor {
    let s = if s.is_finite() { s.clamp(0.0, 1.0) } else { 0.0 };
    let (r, g) = if s < 0.5 { (1.0, 2.0 * s) } else { (2.0 * (1.0 - s), 1.0) };
    RGBColor((r * 230.0) as u8, (g * 200.0) as u8, 40)
}

/// The picture of `estimate` on images `a` and `b` (the images it was made from).
pub fn render(
    a: &RgbImage,
    b: &RgbImage,
    estimate: &Estimate,
    options: &DrawOptions,
) -> Result<RgbImage, DrawError> {
    options.check()?;
    if let Some(c) = &estimate.correspondences {
        check_images(c, a, b)?;
    }
    register_font()?;
    let height = options.height.min(a.height().max(b.height())).max(1);
    let scaled = |i: &RgbImage| {
        let h = height.min(i.height()).max(1);
        let s = f64::from(h) / f64::from(i.height().max(1));
        let w = ((f64::from(i.width()) * s).round() as u32).max(1);
        (imageops::resize(i, w, h, FilterType::Triangle), s)
    };
    let ((sa, fa), (sb, fb)) = (scaled(a), scaled(b));
    let (width, images_h) = (sa.width() + GAP + sb.width(), sa.height().max(sb.height()));
    let mut canvas = RgbImage::from_pixel(width, images_h + CAPTION, Rgb([255, 255, 255]));
    imageops::replace(&mut canvas, &sa, 0, 0);
    let x_b = i64::from(sa.width() + GAP);
    imageops::replace(&mut canvas, &sb, x_b, 0);
    let (w, h) = canvas.dimensions();
    let mut buffer = canvas.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        let scene = Scene { fa, fb, x_b: x_b as f64, b_size: (sb.width(), sb.height()) };
        draw(&root, &scene, estimate, options).map_err(|reason| DrawError::Draw { reason })?;
    }
    RgbImage::from_raw(w, h, buffer)
        .ok_or_else(|| DrawError::Draw { reason: "the bitmap changed size".into() })
}

/// Refuses images that do not hold the matches (every point within the image, to half a
/// pixel), and correspondences whose lists differ in length.
fn check_images(c: &Correspondences, a: &RgbImage, b: &RgbImage) -> Result<(), DrawError> {
    if c.scores.len() != c.len() || c.inliers.len() != c.len() {
        return Err(DrawError::Draw {
            reason: format!(
                "{} matches but {} scores and {} inlier flags",
                c.len(),
                c.scores.len(),
                c.inliers.len()
            ),
        });
    }
    for (which, image, at) in [("a", a, 0), ("b", b, 2)] {
        let (w, h) = (f64::from(image.width()), f64::from(image.height()));
        let inside =
            |x: f64, y: f64| (-0.5..=w + 0.5).contains(&x) && (-0.5..=h + 0.5).contains(&y);
        if let Some(p) = c.points.iter().find(|p| !inside(p[at], p[at + 1])) {
            let (width, height) = image.dimensions();
            return Err(DrawError::NotTheImages { which, width, height, x: p[at], y: p[at + 1] });
        }
    }
    Ok(())
}

/// The picture of `estimate` as PNG file bytes.
pub fn render_png(
    a: &RgbImage,
    b: &RgbImage,
    estimate: &Estimate,
    options: &DrawOptions,
) -> Result<Vec<u8>, DrawError> {
    encode_png(&render(a, b, estimate, options)?)
}

/// A picture as PNG file bytes.
pub(crate) fn encode_png(picture: &RgbImage) -> Result<Vec<u8>, DrawError> {
    crate::plot::encode_png(picture.as_raw(), picture.dimensions())
        .map_err(|source| DrawError::Encode { source })
}

/// Checks that `path` names a PNG file (`.png`, any case).
pub fn check_path(path: &Path) -> Result<(), DrawError> {
    let png =
        path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if png { Ok(()) } else { Err(DrawError::NotPng { path: path.to_path_buf() }) }
}

/// Writes the picture of `estimate` to `path` (a `.png`), atomically ([`crate::atomic`]).
pub fn write_png(
    path: &Path,
    a: &RgbImage,
    b: &RgbImage,
    estimate: &Estimate,
    options: &DrawOptions,
) -> Result<(), DrawError> {
    check_path(path)?;
    let png = render_png(a, b, estimate, options)?;
    crate::atomic::write_atomic(path, |w| std::io::Write::write_all(w, &png))
        .map_err(|source| DrawError::Write { path: path.to_path_buf(), source })
}

/// Where the scaled images lie on the canvas.
struct Scene {
    /// Scales of images a and b.
    fa: f64,
    fb: f64,
    /// Left edge of image b.
    x_b: f64,
    /// Size of scaled image b.
    b_size: (u32, u32),
}

fn px(v: f64) -> i32 {
    v.round().clamp(-1e6, 1e6) as i32
}

/// Indices of at most `n` of `len` items, evenly spread.
fn spread(len: usize, n: usize) -> impl Iterator<Item = usize> {
    let n = n.min(len);
    (0..n).map(move |i| i * len / n)
}

/// The fundamental matrix of a pose solved with `k` (x_b^T F x_a = 0).
fn fundamental(pose: &RelativePose, k: &[Matrix3<f64>; 2]) -> Option<Matrix3<f64>> {
    let t = Vector3::from(pose.t());
    let e = t.cross_matrix() * pose.rotation_matrix();
    let (ka_inv, kb_inv) = (k[0].try_inverse()?, k[1].try_inverse()?);
    Some(kb_inv.transpose() * e * ka_inv)
}

/// The segment of line `l` (l . (x, y, 1) = 0) inside `[0, w] x [0, h]`.
fn clip_line(l: &Vector3<f64>, w: f64, h: f64) -> Option<((f64, f64), (f64, f64))> {
    let mut ends: Vec<(f64, f64)> = Vec::with_capacity(4);
    let mut add = |x: f64, y: f64| {
        if x.is_finite()
            && y.is_finite()
            && (-1e-6..=w + 1e-6).contains(&x)
            && (-1e-6..=h + 1e-6).contains(&y)
        {
            ends.push((x, y));
        }
    };
    if l.y.abs() > 1e-12 {
        add(0.0, -l.z / l.y);
        add(w, -(l.x * w + l.z) / l.y);
    }
    if l.x.abs() > 1e-12 {
        add(-l.z / l.x, 0.0);
        add(-(l.y * h + l.z) / l.x, h);
    }
    let first = *ends.first()?;
    let far = ends.iter().copied().max_by(|p, q| {
        let d = |r: &(f64, f64)| (r.0 - first.0).powi(2) + (r.1 - first.1).powi(2);
        d(p).total_cmp(&d(q))
    })?;
    (far != first).then_some((first, far))
}

/// The caption's two lines: the method, where the pose came from, inliers and confidence;
/// the pose, the intrinsics and what the matches leave undetermined.
pub(crate) fn caption(estimate: &Estimate) -> [String; 2] {
    let pose = estimate.pose.as_ref();
    let r = &estimate.record;
    let Some(pose) = pose else {
        let n = r.inliers.unwrap_or(0);
        return [format!("{}: no pose ({n} inliers)", r.method), String::new()];
    };
    let mut first = r.method.clone();
    if let Some(source) = &r.source {
        first += &format!(" | pose from {source}");
    }
    if let Some(c) = &estimate.correspondences {
        first += &format!(" | {} inliers of {} matches", c.inlier_count(), c.len());
    }
    if let Some(c) = r.confidence {
        first += &format!(" | confidence {c:.2}");
    }
    let t = pose.t();
    let mut second = format!(
        "rotation {:.2} deg | t ({:.3}, {:.3}, {:.3})",
        pose.rotation_angle_deg(),
        t[0],
        t[1],
        t[2]
    );
    if let Some(k) = &r.intrinsics {
        second += &format!(" | intrinsics {k}");
    }
    if let Some(d) = r.degeneracy.as_deref().filter(|d| *d != "none") {
        second += &format!(" | degeneracy {d}");
    }
    [first, second]
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    scene: &Scene,
    estimate: &Estimate,
    options: &DrawOptions,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let a_point = |p: &[f64; 4]| (px(p[0] * scene.fa), px(p[1] * scene.fa));
    let b_point = |p: &[f64; 4]| (px(scene.x_b + p[2] * scene.fb), px(p[3] * scene.fb));
    let pose = estimate.pose;
    if let Some(c) = &estimate.correspondences {
        let inliers: Vec<usize> = (0..c.len()).filter(|&i| c.inliers[i]).collect();
        for i in spread(inliers.len(), options.max_matches).map(|j| inliers[j]) {
            let colour = score_colour(c.scores[i]);
            let (pa, pb) = (a_point(&c.points[i]), b_point(&c.points[i]));
            root.draw(&PathElement::new(vec![pa, pb], colour.mix(0.8).stroke_width(1)))
                .map_err(err)?;
            for p in [pa, pb] {
                root.draw(&Circle::new(p, 2, colour.filled())).map_err(err)?;
            }
        }
        if let Some(f) = pose.as_ref().and_then(|p| fundamental(p, &c.k)) {
            let (w, h) = (f64::from(scene.b_size.0), f64::from(scene.b_size.1));
            for i in spread(inliers.len(), options.epipolar_lines).map(|j| inliers[j]) {
                let p = &c.points[i];
                // the line in b's pixels, then in the scaled picture: x_b = s * x
                let l = f * Vector3::new(p[0], p[1], 1.0);
                let l = Vector3::new(l.x, l.y, l.z * scene.fb);
                let Some(((x0, y0), (x1, y1))) = clip_line(&l, w, h) else { continue };
                let ends = vec![(px(scene.x_b + x0), px(y0)), (px(scene.x_b + x1), px(y1))];
                root.draw(&PathElement::new(ends, RGBColor(40, 120, 255).stroke_width(2)))
                    .map_err(err)?;
                for centre in [a_point(p), b_point(p)] {
                    root.draw(&Circle::new(centre, 5, RGBColor(40, 120, 255).stroke_width(2)))
                        .map_err(err)?;
                }
            }
        }
    }
    let (_, height) = root.dim_in_pixel();
    let top = height.saturating_sub(CAPTION) as i32;
    let font = (FONT_NAME, FONT_SIZE).into_font().color(&BLACK);
    for (i, line) in caption(estimate).iter().enumerate() {
        let y = top + 6 + i as i32 * (FONT_SIZE as i32 + 6);
        root.draw(&Text::new(line.clone(), (8, y), font.clone())).map_err(err)?;
    }
    root.present().map_err(err)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::records::{EstimateRecord, PairRecord};

    fn estimate(with_matches: bool) -> Estimate {
        let pose = RelativePose::from_raw([0.99, 0.0, 0.1, 0.0], [1.0, 0.0, 0.1]).unwrap();
        let mut record =
            EstimateRecord::new("two-stage:default", &PairRecord::default(), Some(&pose), 1.0);
        record.source = Some("matches".into());
        record.confidence = Some(0.8);
        let k = Matrix3::new(100.0, 0.0, 40.0, 0.0, 100.0, 30.0, 0.0, 0.0, 1.0);
        let correspondences = with_matches.then(|| Correspondences {
            points: vec![
                [10.0, 10.0, 20.0, 12.0],
                [50.0, 40.0, 60.0, 41.0],
                [70.0, 5.0, 2.0, 50.0],
            ],
            scores: vec![0.9, 0.1, 0.5],
            inliers: vec![true, true, false],
            k: [k, k],
        });
        Estimate { pose: Some(pose), record, correspondences }
    }

    #[test]
    fn the_picture_holds_both_images_and_a_caption() {
        let a = RgbImage::from_pixel(80, 60, Rgb([10, 10, 10]));
        let b = RgbImage::from_pixel(120, 60, Rgb([200, 200, 200]));
        let options = DrawOptions { epipolar_lines: 0, ..DrawOptions::default() };
        let picture = render(&a, &b, &estimate(true), &options).unwrap();
        assert_eq!(picture.dimensions(), (80 + GAP + 120, 60 + CAPTION));
        // a's and b's pixels where no match is drawn, the caption band white but for text
        assert_eq!(picture.get_pixel(78, 58), &Rgb([10, 10, 10]));
        assert_eq!(picture.get_pixel(80 + GAP + 118, 2), &Rgb([200, 200, 200]));
        let text_pixels = (0..picture.width())
            .flat_map(|x| (60..60 + CAPTION).map(move |y| (x, y)))
            .filter(|&(x, y)| picture.get_pixel(x, y) != &Rgb([255, 255, 255]))
            .count();
        assert!(text_pixels > 100, "caption text drawn: {text_pixels} dark pixels");
        // the first inlier's line starts at its point in a, in its score's colour
        let RGBColor(r, g, bl) = score_colour(0.9);
        let near = |p: &Rgb<u8>| {
            (i32::from(p[0]) - i32::from(r)).abs() < 60
                && (i32::from(p[1]) - i32::from(g)).abs() < 60
                && (i32::from(p[2]) - i32::from(bl)).abs() < 60
        };
        assert!(near(picture.get_pixel(10, 10)), "{:?}", picture.get_pixel(10, 10));
        // the CNN's pose (no matches) and a failure draw too
        render(&a, &b, &estimate(false), &DrawOptions::default()).unwrap();
        let mut failed = estimate(false);
        failed.record.q = None;
        failed.record.t = None;
        failed.pose = None;
        assert_eq!(caption(&failed)[0], "two-stage:default: no pose (0 inliers)");
    }

    #[test]
    fn tall_images_are_scaled_to_the_height_and_small_ones_kept() {
        let a = RgbImage::new(400, 1200);
        let b = RgbImage::new(80, 60);
        let options = DrawOptions { height: 300, ..DrawOptions::default() };
        let picture = render(&a, &b, &estimate(true), &options).unwrap();
        assert_eq!(picture.dimensions(), (100 + GAP + 80, 300 + CAPTION));
        let bad = DrawOptions { height: 0, ..DrawOptions::default() };
        assert!(render(&a, &b, &estimate(true), &bad).unwrap_err().to_string().contains("height"));
        // images too small for the matches: not the ones the estimate was made from
        let small = RgbImage::new(40, 30);
        let err = render(&small, &b, &estimate(true), &options).unwrap_err().to_string();
        assert!(err.contains("image a (40x30)") && err.contains("(50, 40)"), "{err}");
    }

    #[test]
    fn epipolar_lines_pass_through_the_match() {
        let k = Matrix3::new(300.0, 0.0, 160.0, 0.0, 300.0, 120.0, 0.0, 0.0, 1.0);
        let pose = RelativePose::from_raw([0.995, 0.02, 0.09, 0.01], [0.9, 0.1, 0.3]).unwrap();
        let f = fundamental(&pose, &[k, k]).unwrap();
        // a point seen by both cameras: its projection in b lies on its epipolar line
        let x = Vector3::new(0.3, -0.2, 4.0);
        let pa = k * x;
        let pb = k * (pose.rotation_matrix() * x + Vector3::from(pose.t()));
        let (pa, pb) = (pa / pa.z, pb / pb.z);
        let l = f * pa;
        assert!((l.dot(&pb) / l.xy().norm()).abs() < 1e-9);
        let ((x0, y0), (x1, y1)) = clip_line(&l, 320.0, 240.0).unwrap();
        for (x, y) in [(x0, y0), (x1, y1)] {
            assert!((-1e-6..=320.0 + 1e-6).contains(&x) && (-1e-6..=240.0 + 1e-6).contains(&y));
            assert!((l.dot(&Vector3::new(x, y, 1.0)) / l.xy().norm()).abs() < 1e-6);
        }
        // a line missing the image has no segment
        assert!(clip_line(&Vector3::new(0.0, 1.0, 500.0), 320.0, 240.0).is_none());
    }

    #[test]
    fn colours_run_red_yellow_green() {
        assert_eq!(score_colour(0.0), RGBColor(230, 0, 40));
        assert_eq!(score_colour(0.5), RGBColor(230, 200, 40));
        assert_eq!(score_colour(1.0), RGBColor(0, 200, 40));
        assert_eq!(score_colour(f32::NAN), score_colour(0.0));
        assert_eq!(score_colour(7.0), score_colour(1.0));
    }

    #[test]
    fn only_png_paths_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let a = RgbImage::new(96, 64);
        let e = estimate(true);
        let err = write_png(&dir.path().join("m.jpg"), &a, &a, &e, &DrawOptions::default());
        assert!(err.unwrap_err().to_string().contains(".png"));
        let path = dir.path().join("m.PNG");
        write_png(&path, &a, &a, &e, &DrawOptions::default()).unwrap();
        let back = image::open(&path).unwrap();
        assert_eq!((back.width(), back.height()), (96 + GAP + 96, 64 + CAPTION));
    }
}
