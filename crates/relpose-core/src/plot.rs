//! Paper-style cumulative error curves (Melekhov et al. 2017, Fig. 5): for each method, the
//! share of pairs whose error is at or under x degrees, written as SVG or PNG with plotters.
//!
//! Text is drawn with a font embedded in the crate (a DejaVu Sans subset, see
//! `assets/fonts/LICENSE-DejaVu.txt`), so plotting needs no system font libraries.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use image::ImageEncoder as _;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::metrics::{self, CurvePoint, MetricsError};

static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans-subset.ttf");
pub(crate) const FONT_NAME: &str = "relpose-sans";

/// Why a plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// A curve could not be computed from the errors.
    #[error("curve {label:?}: {source}")]
    Curve {
        /// The curve's label.
        label: String,
        /// The metric error.
        #[source]
        source: MetricsError,
    },
    /// There was nothing to plot.
    #[error("no curves to plot")]
    NoCurves,
    /// A histogram was asked of no method.
    #[error("no methods to draw a histogram of")]
    NoHistograms,
    /// The embedded font could not be registered.
    #[error("the embedded plot font is invalid")]
    Font,
    /// Drawing failed.
    #[error("drawing the {format} figure: {reason}")]
    Draw {
        /// `SVG` or `PNG`.
        format: &'static str,
        /// The backend's message.
        reason: String,
    },
    /// The PNG could not be encoded.
    #[error("encoding the PNG figure: {source}")]
    Encode {
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// The file could not be written.
    #[error("writing {}: {source}", .path.display())]
    Write {
        /// The output file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// One method's cumulative curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// The legend label (the method).
    pub label: String,
    /// The curve points, `error_deg` increasing.
    pub points: Vec<CurvePoint>,
}

impl Curve {
    /// The curve of `errors` (degrees, failures as 180) with 0.5-degree bins up to `max_deg`.
    pub fn from_errors(label: &str, errors: &[f64], max_deg: f64) -> Result<Self, PlotError> {
        let points = metrics::cumulative_curve(errors, 0.5, max_deg)
            .map_err(|source| PlotError::Curve { label: label.to_owned(), source })?;
        Ok(Self { label: label.to_owned(), points })
    }
}

/// A figure of cumulative curves sharing one error axis.
#[derive(Debug, Clone, PartialEq)]
pub struct CumulativePlot {
    /// The title, e.g. `Rotation error (ROE)`.
    pub title: String,
    /// The x-axis label, e.g. `ROE (degrees)`.
    pub x_label: String,
    /// The largest error shown, degrees.
    pub max_deg: f64,
    /// The curves, drawn in order.
    pub curves: Vec<Curve>,
}

/// Size of written figures in pixels.
pub(crate) const SIZE: (u32, u32) = (800, 560);

pub(crate) fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT_NAME, FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// The colours of the curves, cycling.
const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The drawing area a figure is drawn on.
pub type Root<DB> = DrawingArea<DB, plotters::coord::Shift>;

/// A figure [`render_svg`] and [`render_png`] draw: the cumulative curves
/// ([`CumulativePlot`]) or the error histogram ([`crate::histogram::HistogramPlot`]).
pub trait Figure {
    /// Refuses a figure with nothing to draw.
    fn check(&self) -> Result<(), PlotError>;

    /// Draws the figure on `root` (of [`SIZE`]); an error is the backend's message.
    fn draw<DB: DrawingBackend>(&self, root: Root<DB>) -> Result<(), String>
    where
        DB::ErrorType: 'static;
}

/// The colour of the `i`-th series (curve or bar), cycling through [`COLOURS`].
pub(crate) fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

/// The font of the figures at `size` pixels.
pub(crate) fn font(size: u32) -> FontDesc<'static> {
    (FONT_NAME, size).into_font()
}

impl Figure for CumulativePlot {
    fn check(&self) -> Result<(), PlotError> {
        if self.curves.is_empty() { Err(PlotError::NoCurves) } else { Ok(()) }
    }

    fn draw<DB: DrawingBackend>(&self, root: Root<DB>) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        draw_curves(root, self)
    }
}

fn draw_curves<DB: DrawingBackend>(root: Root<DB>, plot: &CumulativePlot) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let max = if plot.max_deg.is_finite() && plot.max_deg > 0.0 { plot.max_deg } else { 180.0 };
    let mut chart = ChartBuilder::on(&root)
        .caption(&plot.title, font(22))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..max, 0.0..1.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(&plot.x_label)
        .y_desc("share of pairs")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style(font(14))
        .axis_desc_style(font(16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, curve) in plot.curves.iter().enumerate() {
        let colour = colour(i);
        let points: Vec<(f64, f64)> = curve
            .points
            .iter()
            .filter(|p| p.error_deg <= max)
            .map(|p| (p.error_deg, p.share))
            .collect();
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(curve.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(font(15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

/// The figure as an SVG document.
pub fn render_svg(figure: &impl Figure) -> Result<String, PlotError> {
    figure.check()?;
    register_font()?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, SIZE).into_drawing_area();
        figure.draw(root).map_err(|reason| PlotError::Draw { format: "SVG", reason })?;
    }
    Ok(text)
}

/// The figure as PNG file bytes.
pub fn render_png(figure: &impl Figure) -> Result<Vec<u8>, PlotError> {
    figure.check()?;
    register_font()?;
    let mut buffer = vec![0u8; SIZE.0 as usize * SIZE.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, SIZE).into_drawing_area();
        figure.draw(root).map_err(|reason| PlotError::Draw { format: "PNG", reason })?;
    }
    encode_png(&buffer, SIZE).map_err(|source| PlotError::Encode { source })
}

/// PNG file bytes of an 8-bit RGB bitmap of `size` (width, height).
pub(crate) fn encode_png(rgb: &[u8], size: (u32, u32)) -> Result<Vec<u8>, image::ImageError> {
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png).write_image(
        rgb,
        size.0,
        size.1,
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(png)
}

/// Writes `bytes` to `path` atomically ([`crate::atomic`]).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    crate::atomic::write_atomic(path, |w| w.write_all(bytes))
        .map_err(|source| PlotError::Write { path: path.to_path_buf(), source })
}

/// Writes the figure as SVG, atomically.
pub fn write_svg(figure: &impl Figure, path: &Path) -> Result<(), PlotError> {
    write_file(path, render_svg(figure)?.as_bytes())
}

/// Writes the figure as PNG, atomically.
pub fn write_png(figure: &impl Figure, path: &Path) -> Result<(), PlotError> {
    write_file(path, &render_png(figure)?)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn plot() -> CumulativePlot {
        CumulativePlot {
            title: "Rotation error (ROE)".into(),
            x_label: "ROE (degrees)".into(),
            max_deg: 60.0,
            curves: vec![
                Curve::from_errors("cnn:default", &[1.0, 3.0, 8.0, 25.0, 180.0], 60.0).unwrap(),
                Curve::from_errors("sift+5pt", &[0.5, 0.7, 2.0, 90.0], 60.0).unwrap(),
            ],
        }
    }

    #[test]
    fn writes_svg_and_png() {
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("roe.svg");
        write_svg(&plot(), &svg).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg") && text.contains("cnn:default") && text.contains("sift+5pt"));
        let png = dir.path().join("roe.png");
        write_png(&plot(), &png).unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), SIZE);
        // Something other than the white background was drawn, in both curve colours.
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(COLOURS[0]) && has(COLOURS[1]));
    }

    #[test]
    fn figures_are_replaced_whole_not_rewritten_in_place() {
        use std::io::Read as _;
        let dir = tempfile::tempdir().unwrap();
        for (name, png) in [("roe.svg", false), ("roe.png", true)] {
            let path = dir.path().join(name);
            std::fs::write(&path, "old figure").unwrap();
            // A reader of the old file (a viewer, a copy in progress) keeps seeing it whole.
            let mut reader = std::fs::File::open(&path).unwrap();
            if png { write_png(&plot(), &path) } else { write_svg(&plot(), &path) }.unwrap();
            let mut old = String::new();
            reader.read_to_string(&mut old).unwrap();
            assert_eq!(old, "old figure");
            assert_ne!(std::fs::read(&path).unwrap(), b"old figure");
        }
        // No temporary file stays behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn empty_inputs_are_errors() {
        assert!(matches!(Curve::from_errors("x", &[], 30.0), Err(PlotError::Curve { .. })));
        let mut p = plot();
        p.curves.clear();
        assert!(matches!(write_svg(&p, Path::new("/tmp/never.svg")), Err(PlotError::NoCurves)));
    }
}
