//! The histogram of an evaluation's pose errors (`errors.svg`/`errors.png` of `relpose eval`):
//! for each method, the share of its pairs whose pose error max(ROE, RTE) falls in each of
//! [`EDGES_DEG`]'s bins, failures counting as 180 degrees; one bar a method in each bin, its
//! count of pairs above it.
//!
//! Drawn with the plots' plotter and font ([`crate::plot`]), as SVG or PNG.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::{self, Figure, PlotError, Root};

/// The bins' edges in degrees: 0-1, 1-2, 2-5, 5-10, 10-20, 20-45, 45-90, 90-180. A bin holds
/// its lower edge, not its upper one; the last holds 180 (failures).
pub const EDGES_DEG: [f64; BINS + 1] = [0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 45.0, 90.0, 180.0];

/// The number of bins.
pub const BINS: usize = 8;

/// The bin of an error in degrees: below 1 the first, 90 and above (and a NaN, which no
/// checked record holds) the last.
pub fn bin_of(error_deg: f64) -> usize {
    EDGES_DEG[1..BINS].iter().position(|&upper| error_deg < upper).unwrap_or(BINS - 1)
}

/// A bin's label, `"2-5"`.
pub fn bin_label(bin: usize) -> String {
    let edge = |i: usize| EDGES_DEG.get(i).copied().unwrap_or(180.0);
    format!("{}-{}", edge(bin), edge(bin + 1))
}

/// One method's histogram.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ErrorHistogram {
    /// The legend label (the method).
    pub label: String,
    /// Pairs in each bin.
    pub counts: [usize; BINS],
}

impl ErrorHistogram {
    /// The histogram of `errors` (degrees, failures as 180).
    pub fn from_errors(label: &str, errors: &[f64]) -> Self {
        let mut counts = [0; BINS];
        for &e in errors {
            counts[bin_of(e)] += 1;
        }
        Self { label: label.to_owned(), counts }
    }

    /// Pairs counted.
    pub fn total(&self) -> usize {
        self.counts.iter().sum()
    }

    /// The legend entry: the label and the pairs counted, `"cnn:default (55 pairs)"`.
    pub fn legend(&self) -> String {
        let n = self.total();
        format!("{} ({n} pair{})", self.label, if n == 1 { "" } else { "s" })
    }

    /// The share of the pairs in each bin (all 0 for no pairs).
    pub fn shares(&self) -> [f64; BINS] {
        let total = self.total().max(1) as f64;
        self.counts.map(|c| c as f64 / total)
    }
}

/// A figure of histograms sharing the bins.
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramPlot {
    /// The title.
    pub title: String,
    /// The methods' histograms, drawn in order (bars left to right within a bin).
    pub histograms: Vec<ErrorHistogram>,
}

impl HistogramPlot {
    /// The top of the share axis: room above the highest bar for the legend, in tenths.
    fn y_max(&self) -> f64 {
        let highest =
            self.histograms.iter().flat_map(|h| h.shares()).fold(0.0_f64, |a, b| a.max(b));
        let room = 1.25 + 0.08 * self.histograms.len() as f64;
        ((highest * room * 10.0).ceil() / 10.0).clamp(0.1, 1.0)
    }
}

impl Figure for HistogramPlot {
    fn check(&self) -> Result<(), PlotError> {
        if self.histograms.is_empty() { Err(PlotError::NoHistograms) } else { Ok(()) }
    }

    fn draw<DB: DrawingBackend>(&self, root: Root<DB>) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, plot::font(22))
            .margin(16)
            .x_label_area_size(52)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..BINS as f64, 0.0..self.y_max())
            .map_err(err)?;
        // No x labels from the mesh: each bin's label is drawn under its middle below.
        chart
            .configure_mesh()
            .x_labels(0)
            .x_desc("max(ROE, RTE), degrees (a failure counts as 180)")
            .y_desc("share of pairs")
            .y_label_formatter(&|v| format!("{:.0}%", 100.0 * v))
            .label_style(plot::font(14))
            .axis_desc_style(plot::font(16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err)?;
        let y_max = self.y_max();
        for bin in 1..BINS {
            let x = bin as f64;
            let line = PathElement::new(vec![(x, 0.0), (x, y_max)], RGBColor(225, 225, 225));
            chart.draw_series([line]).map_err(err)?;
        }
        let width = 0.8 / self.histograms.len() as f64;
        for (i, h) in self.histograms.iter().enumerate() {
            let colour = plot::colour(i);
            let bars = h.shares().into_iter().enumerate().map(move |(bin, share)| {
                let x = bin as f64 + 0.1 + i as f64 * width;
                Rectangle::new([(x, 0.0), (x + width, share)], colour.filled())
            });
            chart.draw_series(bars).map_err(err)?.label(h.legend()).legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled())
            });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(plot::font(15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        let style = plot::font(14).into_text_style(&root).pos(Pos::new(HPos::Center, VPos::Top));
        for bin in 0..BINS {
            let (x, y) = chart.backend_coord(&(bin as f64 + 0.5, 0.0));
            root.draw(&Text::new(bin_label(bin), (x, y + 6), style.clone())).map_err(err)?;
        }
        // Each bar's count above it (on the root, so that a full bar's is not clipped).
        let above = plot::font(12).into_text_style(&root).pos(Pos::new(HPos::Center, VPos::Bottom));
        for (i, h) in self.histograms.iter().enumerate() {
            for (bin, (&count, share)) in h.counts.iter().zip(h.shares()).enumerate() {
                if count > 0 {
                    let x = bin as f64 + 0.1 + (i as f64 + 0.5) * width;
                    let (x, y) = chart.backend_coord(&(x, share));
                    root.draw(&Text::new(count.to_string(), (x, y - 2), above.clone()))
                        .map_err(err)?;
                }
            }
        }
        root.present().map_err(err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_fall_in_the_bin_of_their_lower_edge_and_failures_in_the_last() {
        let errors = [0.0, 0.99, 1.0, 4.9, 5.0, 44.9, 45.0, 90.0, 179.0, 180.0, f64::NAN];
        let h = ErrorHistogram::from_errors("m", &errors);
        assert_eq!(h.counts, [2, 1, 1, 1, 0, 1, 1, 4]);
        assert_eq!(h.total(), errors.len());
        assert!((h.shares()[7] - 4.0 / 11.0).abs() < 1e-12);
        assert_eq!(bin_label(0), "0-1");
        assert_eq!(bin_label(7), "90-180");
        // No errors: empty bins, no division by zero.
        let empty = ErrorHistogram::from_errors("none", &[]);
        assert_eq!((empty.counts, empty.shares()), ([0; BINS], [0.0; BINS]));
    }

    fn figure() -> HistogramPlot {
        HistogramPlot {
            title: "Pose error".into(),
            histograms: vec![
                ErrorHistogram::from_errors("cnn:default", &[0.5, 3.0, 8.0, 25.0, 180.0]),
                ErrorHistogram::from_errors("sift+5pt", &[0.2, 0.7, 1.5, 60.0]),
                ErrorHistogram::from_errors("no-gt", &[]),
            ],
        }
    }

    #[test]
    fn renders_bars_labels_and_legend() {
        let svg = plot::render_svg(&figure()).unwrap();
        for text in ["cnn:default (5 pairs)", "sift+5pt (4 pairs)", "no-gt (0 pairs)", "90-180"] {
            assert!(svg.contains(text), "{text} missing");
        }
        let png = plot::render_png(&figure()).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), plot::SIZE);
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(plot::colour(0)) && has(plot::colour(1)));
        // The highest share (sift's 2 of 4 in 0-1) fits under the axis' top.
        assert!(figure().y_max() >= 0.5 && figure().y_max() <= 1.0);
    }

    #[test]
    fn no_methods_is_an_error() {
        let none = HistogramPlot { title: "x".into(), histograms: vec![] };
        assert!(matches!(plot::render_svg(&none), Err(PlotError::NoHistograms)));
        assert!(matches!(plot::render_png(&none), Err(PlotError::NoHistograms)));
    }
}
