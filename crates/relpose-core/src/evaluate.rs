//! Evaluation summaries, one schema for every caller: [`MethodSummary`] is what `relpose eval`,
//! `relpose.metrics.summary`-based reports (`python -m relpose.report`) and training's
//! evaluation (`python -m relpose.train.evaluate`) write to `summary.json` (docs/FORMATS.md
//! "Summary"), and [`write_curves`] draws their cumulative error curves (the paper's Fig. 5)
//! with the one plotter, [`crate::plot`].
//!
//! A summary is made from estimate records ([`EstimateRecord`], built by
//! [`EstimateRecord::new`]): failures count as
//! [`FAILURE_ERROR_DEG`](crate::metrics::FAILURE_ERROR_DEG), records without ground
//! truth are counted in `pairs` but not in the error statistics.

use std::io::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::histogram::{ErrorHistogram, HistogramPlot};
use crate::metrics::{ErrorSummary, MetricsError};
use crate::plot::{self, CumulativePlot, Curve, PlotError};
use crate::records::{EstimateRecord, RecordsError};

/// One method's summary on one set of pairs: an entry of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// The method, e.g. `cnn:default`.
    pub method: String,
    /// The evaluation set, where a summary covers several (training's evaluation); absent
    /// otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub set: Option<String>,
    /// Records summarised (pairs), with or without ground truth.
    pub pairs: usize,
    /// Records whose method found no pose (each counts as 180 degrees).
    pub failures: usize,
    /// ROE over the records with ground truth (`count` of them).
    pub roe: ErrorSummary,
    /// RTE over the records with ground truth.
    pub rte: ErrorSummary,
    /// AUC@5 of the pose error max(ROE, RTE) over the records with both ground truths, a share
    /// in [0, 1] ([`crate::metrics::pose_auc`]); absent in summaries written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auc_5: Option<f64>,
    /// AUC@10, as `auc_5`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auc_10: Option<f64>,
    /// AUC@20, as `auc_5`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auc_20: Option<f64>,
    /// Mean of the records' `time_ms`.
    pub time_ms_mean: f64,
    /// Median of the records' `time_ms`.
    pub time_ms_median: f64,
}

/// One method's errors (failures as 180 degrees), in the order of its records: what the
/// summary and the curves are made of.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodErrors {
    /// The method.
    pub method: String,
    /// ROE of each record with ground truth.
    pub roe: Vec<f64>,
    /// RTE of each record with ground truth.
    pub rte: Vec<f64>,
    /// The pose error max(ROE, RTE) of each record with both ground truths.
    pub pose: Vec<f64>,
}

impl MethodErrors {
    /// The errors of `method`'s `records`.
    pub fn from_records(method: &str, records: &[EstimateRecord]) -> Self {
        Self {
            method: method.to_owned(),
            roe: records.iter().filter_map(EstimateRecord::roe_or_failure).collect(),
            rte: records.iter().filter_map(EstimateRecord::rte_or_failure).collect(),
            pose: records.iter().filter_map(pose_error).collect(),
        }
    }
}

/// A record's pose error max(ROE, RTE), failures as 180 degrees; `None` without both ground
/// truths.
pub fn pose_error(record: &EstimateRecord) -> Option<f64> {
    Some(record.roe_or_failure()?.max(record.rte_or_failure()?))
}

impl MethodSummary {
    /// The summary of `method`'s `records` (on the set `set`, if named). An error when no
    /// record has ground truth ([`MetricsError::Summary`] says which method and which error).
    pub fn from_records(
        method: &str,
        set: Option<&str>,
        records: &[EstimateRecord],
    ) -> Result<Self, MetricsError> {
        let errors = MethodErrors::from_records(method, records);
        let summary = |what: &'static str, e: &[f64]| {
            ErrorSummary::from_errors(e).map_err(|source| MetricsError::Summary {
                method: method.to_owned(),
                what,
                source: Box::new(source),
            })
        };
        let roe = summary("ROE", &errors.roe)?;
        let rte = summary("RTE", &errors.rte)?;
        let [auc_5, auc_10, auc_20] =
            crate::metrics::AUC_THRESHOLDS_DEG.map(|t| crate::metrics::pose_auc(&errors.pose, t));
        let mut times: Vec<f64> = records.iter().map(|r| r.time_ms).collect();
        times.sort_by(f64::total_cmp);
        Ok(Self {
            method: method.to_owned(),
            set: set.map(str::to_owned),
            pairs: records.len(),
            failures: records.iter().filter(|r| r.failed).count(),
            roe,
            rte,
            auc_5,
            auc_10,
            auc_20,
            time_ms_mean: times.iter().sum::<f64>() / times.len().max(1) as f64,
            time_ms_median: median_sorted(&times),
        })
    }
}

/// The median of sorted values (the mean of the middle two for an even count; 0 for none).
fn median_sorted(sorted: &[f64]) -> f64 {
    match sorted.len() {
        0 => 0.0,
        n if n % 2 == 1 => sorted[n / 2],
        n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

/// Summaries as the text of `summary.json`: a pretty-printed JSON array and a newline.
pub fn summaries_json(summaries: &[MethodSummary]) -> Result<String, serde_json::Error> {
    Ok(serde_json::to_string_pretty(summaries)? + "\n")
}

/// Writes `summary.json` atomically ([`crate::atomic`]).
pub fn write_summaries(path: &Path, summaries: &[MethodSummary]) -> Result<(), RecordsError> {
    let text = summaries_json(summaries)
        .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
    crate::atomic::write_atomic(path, |w| w.write_all(text.as_bytes()))
        .map_err(|source| RecordsError::Io { path: path.to_path_buf(), source })
}

/// Reads a `summary.json` back.
pub fn read_summaries(path: &Path) -> Result<Vec<MethodSummary>, RecordsError> {
    let text = crate::records::read_text(path)?;
    serde_json::from_str(&text)
        .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })
}

/// The two figures of an evaluation, ROE then RTE, one curve per method, errors up to
/// `max_deg`; `title` (a set's name, say) is put before the figures' own titles.
pub fn curve_figures(
    methods: &[MethodErrors],
    max_deg: f64,
    title: Option<&str>,
) -> Result<[CumulativePlot; 2], PlotError> {
    let figure = |what: &str, axis: &str, pick: fn(&MethodErrors) -> &[f64]| {
        let curves = methods
            .iter()
            .map(|m| Curve::from_errors(&m.method, pick(m), max_deg))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(CumulativePlot {
            title: title.map_or_else(|| what.to_owned(), |t| format!("{t}: {what}")),
            x_label: axis.to_owned(),
            max_deg,
            curves,
        })
    };
    Ok([
        figure("Rotation error (ROE)", "ROE (degrees)", |m| &m.roe)?,
        figure("Translation direction error (RTE)", "RTE (degrees)", |m| &m.rte)?,
    ])
}

/// The files of [`curve_figures`], rendered: `<roe_stem>.svg`, `<roe_stem>.png`,
/// `<rte_stem>.svg`, `<rte_stem>.png` in `dir` with their bytes (rendered before anything
/// is written, so that a caller can check everything first).
pub fn render_curves(
    dir: &Path,
    stems: [&str; 2],
    figures: &[CumulativePlot; 2],
) -> Result<Vec<(std::path::PathBuf, Vec<u8>)>, PlotError> {
    let mut out = Vec::with_capacity(4);
    for (stem, figure) in stems.iter().zip(figures) {
        out.push((dir.join(format!("{stem}.svg")), plot::render_svg(figure)?.into_bytes()));
        out.push((dir.join(format!("{stem}.png")), plot::render_png(figure)?));
    }
    Ok(out)
}

/// The histogram of the pose errors of `methods` ([`crate::histogram`]), rendered:
/// `<stem>.svg` and `<stem>.png` in `dir` with their bytes.
pub fn render_histogram(
    dir: &Path,
    stem: &str,
    methods: &[MethodErrors],
) -> Result<Vec<(std::path::PathBuf, Vec<u8>)>, PlotError> {
    let figure = HistogramPlot {
        title: "Pose error max(ROE, RTE) per pair".to_owned(),
        histograms: methods
            .iter()
            .map(|m| ErrorHistogram::from_errors(&m.method, &m.pose))
            .collect(),
    };
    Ok(vec![
        (dir.join(format!("{stem}.svg")), plot::render_svg(&figure)?.into_bytes()),
        (dir.join(format!("{stem}.png")), plot::render_png(&figure)?),
    ])
}

/// Draws and writes the curves of `methods` (see [`curve_figures`], [`render_curves`]), each
/// file atomically; returns the files written.
pub fn write_curves(
    dir: &Path,
    stems: [&str; 2],
    methods: &[MethodErrors],
    max_deg: f64,
    title: Option<&str>,
) -> Result<Vec<std::path::PathBuf>, PlotError> {
    let files = render_curves(dir, stems, &curve_figures(methods, max_deg, title)?)?;
    for (path, bytes) in &files {
        plot::write_file(path, bytes)?;
    }
    Ok(files.into_iter().map(|(p, _)| p).collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::metrics::FAILURE_ERROR_DEG;
    use crate::pose::RelativePose;
    use crate::records::PairRecord;

    fn pair(k: usize) -> PairRecord {
        PairRecord {
            id_a: Some(format!("{k}")),
            id_b: Some(format!("{}", k + 1)),
            q: Some([1.0, 0.0, 0.0, 0.0]),
            t: Some([0.0, 0.0, 1.0]),
            ..PairRecord::default()
        }
    }

    #[test]
    fn summary_of_records_counts_failures_as_180() {
        let exact = RelativePose::from_raw([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).unwrap();
        let records = vec![
            EstimateRecord::new("m", &pair(0), Some(&exact), 2.0),
            EstimateRecord::new("m", &pair(1), None, 4.0),
            EstimateRecord::new("m", &pair(2), Some(&exact), 9.0),
            // No ground truth: a pair, not an error.
            EstimateRecord::new("m", &PairRecord::default(), Some(&exact), 1.0),
        ];
        let errors = MethodErrors::from_records("m", &records);
        assert_eq!(errors.pose, [0.0, FAILURE_ERROR_DEG, 0.0]);
        assert_eq!(pose_error(&records[3]), None);
        let s = MethodSummary::from_records("m", Some("set"), &records).unwrap();
        assert_eq!((s.pairs, s.failures, s.roe.count, s.rte.count), (4, 1, 3, 3));
        assert_eq!(s.roe.max_deg, FAILURE_ERROR_DEG);
        assert_eq!(s.roe.median_deg, 0.0);
        assert_eq!((s.time_ms_mean, s.time_ms_median), (4.0, 3.0));
        // One serialisation: the shares are flat `under_<deg>` keys, `set` only when given.
        let json: serde_json::Value =
            serde_json::from_str(&summaries_json(std::slice::from_ref(&s)).unwrap()).unwrap();
        assert_eq!(json[0]["set"], "set");
        assert!((json[0]["roe"]["under_10"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        write_summaries(&path, std::slice::from_ref(&s)).unwrap();
        assert_eq!(read_summaries(&path).unwrap(), vec![s]);
        let unset = MethodSummary::from_records("m", None, &records[..1]).unwrap();
        assert!(!summaries_json(&[unset]).unwrap().contains("\"set\""));
    }

    #[test]
    fn no_ground_truth_is_an_error_naming_the_method() {
        let records = vec![EstimateRecord::new("sift", &PairRecord::default(), None, 1.0)];
        let err = MethodSummary::from_records("sift", None, &records).unwrap_err();
        assert!(err.to_string().contains("sift") && err.to_string().contains("ROE"), "{err}");
    }

    #[test]
    fn curves_are_written_for_each_error() {
        let methods = [
            MethodErrors {
                method: "alpha".into(),
                roe: vec![1.0, 5.0],
                rte: vec![2.0, 180.0],
                pose: vec![2.0, 180.0],
            },
            MethodErrors { method: "beta".into(), roe: vec![3.0], rte: vec![4.0], pose: vec![4.0] },
        ];
        let dir = tempfile::tempdir().unwrap();
        let files = write_curves(dir.path(), ["roe", "rte"], &methods, 90.0, Some("s")).unwrap();
        assert_eq!(files.len(), 4);
        let svg = std::fs::read_to_string(dir.path().join("rte.svg")).unwrap();
        assert!(svg.contains("s: Translation direction error") && svg.contains("beta"), "{svg}");
        assert!(write_curves(dir.path(), ["x", "y"], &[], 90.0, None).is_err());
        let files = render_histogram(dir.path(), "errors", &methods).unwrap();
        let names: Vec<_> = files.iter().map(|(p, _)| p.file_name().unwrap()).collect();
        assert_eq!(names, ["errors.svg", "errors.png"]);
        let svg = String::from_utf8(files[0].1.clone()).unwrap();
        assert!(svg.contains("alpha (2 pairs)") && svg.contains("beta (1 pair)"), "{svg}");
        assert!(matches!(render_histogram(dir.path(), "e", &[]), Err(PlotError::NoHistograms)));
    }
}
