//! Reading pair lists and reading/writing estimate records (docs/FORMATS.md), as JSON arrays
//! or CSV with vectors flattened (`q_w,q_x,q_y,q_z`, `t_x,t_y,t_z`, `q_gt_w..`, `t_gt_x..`,
//! `k_a_0..k_a_8`, `size_a_w,size_a_h`; null is an empty cell). The format is chosen by the
//! file extension: `.csv` is CSV, anything else JSON.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::metrics::{self, FAILURE_ERROR_DEG};
use crate::pose::RelativePose;

/// Why a pair list or estimates file could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordsError {
    /// The file could not be read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The JSON is malformed or does not have the documented fields.
    #[error("{}: {source}", .path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// The CSV is malformed.
    #[error("{}: {source}", .path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: csv::Error,
    },
    /// A CSV cell could not be parsed.
    #[error("{}: row {row}, column {column}: {value:?} is not {expected}", .path.display())]
    Cell {
        /// The file.
        path: PathBuf,
        /// 1-based data row.
        row: usize,
        /// The column name.
        column: String,
        /// The cell.
        value: String,
        /// What it should be.
        expected: &'static str,
    },
    /// A CSV file lacks a required column.
    #[error("{}: no column {column}", .path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// The file holds no records.
    #[error("{}: the list is empty", .path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// One entry of a pair list (`relpose pairs`). Every field is optional when reading, so that
/// hand-written lists of just `image_a`/`image_b` work too.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PairRecord {
    /// Scene name.
    pub scene: Option<String>,
    /// View index of image a in the scene.
    pub index_a: Option<usize>,
    /// View index of image b in the scene.
    pub index_b: Option<usize>,
    /// View id of image a.
    pub id_a: Option<String>,
    /// View id of image b.
    pub id_b: Option<String>,
    /// Path of image a (relative paths are relative to an images folder or the list's folder).
    pub image_a: Option<String>,
    /// Path of image b.
    pub image_b: Option<String>,
    /// Size [w, h] the intrinsics of a are for.
    pub size_a: Option<[u32; 2]>,
    /// Size [w, h] the intrinsics of b are for.
    pub size_b: Option<[u32; 2]>,
    /// Intrinsics of a, row-major.
    pub k_a: Option<[f64; 9]>,
    /// Intrinsics of b, row-major.
    pub k_b: Option<[f64; 9]>,
    /// Ground-truth rotation (w, x, y, z), camera a -> camera b.
    pub q: Option<[f64; 4]>,
    /// Ground-truth unit translation direction.
    pub t: Option<[f64; 3]>,
    /// Frustum overlap in [0, 1].
    pub overlap: Option<f64>,
    /// Distance between the camera centres.
    pub baseline: Option<f64>,
    /// Angle between the optical axes, degrees.
    pub axis_angle_deg: Option<f64>,
}

/// One estimate record (`relpose eval`, `relpose infer --pairs`, the Python baselines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateRecord {
    /// The method, e.g. `cnn:default`.
    pub method: String,
    /// As in the pair list.
    #[serde(default)]
    pub id_a: Option<String>,
    /// As in the pair list.
    #[serde(default)]
    pub id_b: Option<String>,
    /// As in the pair list.
    #[serde(default)]
    pub image_a: Option<String>,
    /// As in the pair list.
    #[serde(default)]
    pub image_b: Option<String>,
    /// Estimated rotation (w, x, y, z); null when the method found no pose.
    #[serde(default)]
    pub q: Option<[f64; 4]>,
    /// Estimated unit translation; null when the method found no pose.
    #[serde(default)]
    pub t: Option<[f64; 3]>,
    /// Ground-truth rotation, when known.
    #[serde(default)]
    pub q_gt: Option<[f64; 4]>,
    /// Ground-truth translation, when known.
    #[serde(default)]
    pub t_gt: Option<[f64; 3]>,
    /// Rotation error in degrees (180 for a failure), when the ground truth is known.
    #[serde(default)]
    pub roe_deg: Option<f64>,
    /// Translation angle error in degrees (180 for a failure), when the ground truth is known.
    #[serde(default)]
    pub rte_deg: Option<f64>,
    /// The method found no pose.
    pub failed: bool,
    /// Inlier count of feature-based methods.
    #[serde(default)]
    pub inliers: Option<u64>,
    /// Wall time spent on this pair, ms.
    #[serde(default)]
    pub time_ms: f64,
}

impl EstimateRecord {
    /// The record of `method`'s estimate (or failure, `None`) on `pair`, with errors when the
    /// pair has a ground truth.
    pub fn new(
        method: &str,
        pair: &PairRecord,
        estimate: Option<&RelativePose>,
        time_ms: f64,
    ) -> Self {
        let (q, t) = match estimate {
            Some(p) => (Some(p.q_wxyz()), Some(p.t())),
            None => (None, None),
        };
        let (roe_deg, rte_deg) = match (pair.q, pair.t, q, t) {
            (Some(qg), Some(tg), Some(q), Some(t)) => (
                Some(metrics::rotation_error_deg(q, qg).unwrap_or(FAILURE_ERROR_DEG)),
                Some(metrics::translation_angle_error_deg(t, tg).unwrap_or(FAILURE_ERROR_DEG)),
            ),
            (Some(_), Some(_), _, _) => (Some(FAILURE_ERROR_DEG), Some(FAILURE_ERROR_DEG)),
            _ => (None, None),
        };
        Self {
            method: method.to_owned(),
            id_a: pair.id_a.clone(),
            id_b: pair.id_b.clone(),
            image_a: pair.image_a.clone(),
            image_b: pair.image_b.clone(),
            q,
            t,
            q_gt: pair.q,
            t_gt: pair.t,
            roe_deg,
            rte_deg,
            failed: estimate.is_none(),
            inliers: None,
            time_ms,
        }
    }

    /// ROE with failures as 180 degrees; `None` without ground truth.
    pub fn roe_or_failure(&self) -> Option<f64> {
        if self.failed && self.q_gt.is_some() { Some(FAILURE_ERROR_DEG) } else { self.roe_deg }
    }

    /// RTE with failures as 180 degrees; `None` without ground truth.
    pub fn rte_or_failure(&self) -> Option<f64> {
        if self.failed && self.t_gt.is_some() { Some(FAILURE_ERROR_DEG) } else { self.rte_deg }
    }
}

fn is_csv(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

fn read_text(path: &Path) -> Result<String, RecordsError> {
    crate::io::max_file_bytes()
        .and_then(|max| crate::io::read_text_limited(path, max))
        .map_err(|source| RecordsError::Io { path: path.to_path_buf(), source })
}

/// Reads a pair list (JSON array, or CSV by extension). An empty list is an error.
pub fn read_pairs(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    let pairs = if is_csv(path) {
        read_pairs_csv(path)?
    } else {
        serde_json::from_str(&read_text(path)?)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?
    };
    if pairs.is_empty() {
        return Err(RecordsError::Empty { path: path.to_path_buf() });
    }
    Ok(pairs)
}

/// Reads estimate records (JSON array, or CSV by extension).
pub fn read_estimates(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    let records = if is_csv(path) {
        read_estimates_csv(path)?
    } else {
        serde_json::from_str(&read_text(path)?)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?
    };
    if records.is_empty() {
        return Err(RecordsError::Empty { path: path.to_path_buf() });
    }
    Ok(records)
}

/// Creates the folders above `path` that do not exist yet.
fn create_parent(path: &Path) -> std::io::Result<()> {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(parent) => std::fs::create_dir_all(parent),
        None => Ok(()),
    }
}

/// Writes estimate records (JSON array, or CSV by extension).
pub fn write_estimates(path: &Path, records: &[EstimateRecord]) -> Result<(), RecordsError> {
    let io = |source| RecordsError::Io { path: path.to_path_buf(), source };
    create_parent(path).map_err(io)?;
    if is_csv(path) {
        let mut w = csv::Writer::from_path(path)
            .map_err(|source| RecordsError::Csv { path: path.to_path_buf(), source })?;
        let csv_err = |source| RecordsError::Csv { path: path.to_path_buf(), source };
        w.write_record(ESTIMATE_COLUMNS).map_err(csv_err)?;
        for r in records {
            w.write_record(estimate_row(r)).map_err(csv_err)?;
        }
        w.flush().map_err(io)?;
        Ok(())
    } else {
        let text = serde_json::to_string_pretty(records)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        std::fs::write(path, text + "\n").map_err(io)
    }
}

/// The columns of the pair-list CSV, in order (vectors flattened as the reader expects).
pub fn pair_columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "scene", "index_a", "index_b", "id_a", "id_b", "image_a", "image_b", "size_a_w",
        "size_a_h", "size_b_w", "size_b_h",
    ]
    .map(String::from)
    .to_vec();
    c.extend((0..9).map(|i| format!("k_a_{i}")));
    c.extend((0..9).map(|i| format!("k_b_{i}")));
    c.extend(
        ["q_w", "q_x", "q_y", "q_z", "t_x", "t_y", "t_z", "overlap", "baseline", "axis_angle_deg"]
            .map(String::from),
    );
    c
}

fn pair_row(r: &crate::pairs::Pair) -> Vec<String> {
    let path =
        |p: &Option<PathBuf>| p.as_ref().map_or_else(String::new, |p| p.display().to_string());
    let mut row = vec![
        r.scene.clone(),
        r.index_a.to_string(),
        r.index_b.to_string(),
        r.id_a.clone(),
        r.id_b.clone(),
    ];
    row.extend([path(&r.image_a), path(&r.image_b)]);
    row.extend(r.size_a.iter().chain(&r.size_b).map(u32::to_string));
    row.extend(r.k_a.iter().chain(&r.k_b).chain(&r.q).chain(&r.t).map(f64::to_string));
    row.extend([r.overlap, r.baseline, r.axis_angle_deg].map(|v| v.to_string()));
    row
}

/// Writes a generated pair list as JSON or CSV to `out` (a file, its parent folders created,
/// or standard output when `None`), in the format [`read_pairs`] reads back.
pub fn write_pairs(
    out: Option<&Path>,
    pairs: &[crate::pairs::Pair],
    csv: bool,
) -> Result<(), RecordsError> {
    let label = out.map_or_else(|| PathBuf::from("<stdout>"), Path::to_path_buf);
    let io = |source| RecordsError::Io { path: label.clone(), source };
    let writer: Box<dyn std::io::Write> = match out {
        Some(path) => {
            create_parent(path).map_err(io)?;
            Box::new(std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?))
        }
        None => Box::new(std::io::stdout().lock()),
    };
    if csv {
        let mut w = csv::Writer::from_writer(writer);
        let csv_err = |source| RecordsError::Csv { path: label.clone(), source };
        w.write_record(pair_columns()).map_err(csv_err)?;
        for r in pairs {
            w.write_record(pair_row(r)).map_err(csv_err)?;
        }
        w.flush().map_err(io)
    } else {
        let mut w = writer;
        serde_json::to_writer_pretty(&mut w, pairs)
            .map_err(|source| RecordsError::Json { path: label.clone(), source })?;
        writeln!(w).and_then(|()| w.flush()).map_err(io)
    }
}

/// The columns of the estimates CSV, in order (as `relpose.baselines.records` writes them).
pub const ESTIMATE_COLUMNS: [&str; 24] = [
    "method", "id_a", "id_b", "image_a", "image_b", "q_w", "q_x", "q_y", "q_z", "t_x", "t_y",
    "t_z", "q_gt_w", "q_gt_x", "q_gt_y", "q_gt_z", "t_gt_x", "t_gt_y", "t_gt_z", "roe_deg",
    "rte_deg", "failed", "inliers", "time_ms",
];

fn opt<T: ToString>(v: &Option<T>) -> String {
    v.as_ref().map_or_else(String::new, ToString::to_string)
}

fn vec_cells<const N: usize>(v: &Option<[f64; N]>) -> Vec<String> {
    match v {
        Some(a) => a.iter().map(f64::to_string).collect(),
        None => vec![String::new(); N],
    }
}

fn estimate_row(r: &EstimateRecord) -> Vec<String> {
    let mut row =
        vec![r.method.clone(), opt(&r.id_a), opt(&r.id_b), opt(&r.image_a), opt(&r.image_b)];
    row.extend(vec_cells(&r.q));
    row.extend(vec_cells(&r.t));
    row.extend(vec_cells(&r.q_gt));
    row.extend(vec_cells(&r.t_gt));
    row.extend([
        opt(&r.roe_deg),
        opt(&r.rte_deg),
        r.failed.to_string(),
        opt(&r.inliers),
        r.time_ms.to_string(),
    ]);
    row
}

/// A CSV row with named access.
struct Row<'a> {
    path: &'a Path,
    row: usize,
    headers: &'a csv::StringRecord,
    record: csv::StringRecord,
}

impl Row<'_> {
    fn cell(&self, column: &str) -> Option<&str> {
        let i = self.headers.iter().position(|h| h.trim() == column)?;
        self.record.get(i).map(str::trim).filter(|s| !s.is_empty())
    }

    fn string(&self, column: &str) -> Option<String> {
        self.cell(column).map(str::to_owned)
    }

    fn parse<T: std::str::FromStr>(
        &self,
        column: &str,
        expected: &'static str,
    ) -> Result<Option<T>, RecordsError> {
        match self.cell(column) {
            None => Ok(None),
            Some(v) => v.parse::<T>().map(Some).map_err(|_| RecordsError::Cell {
                path: self.path.to_path_buf(),
                row: self.row,
                column: column.to_owned(),
                value: v.to_owned(),
                expected,
            }),
        }
    }

    fn vector<const N: usize>(&self, names: [String; N]) -> Result<Option<[f64; N]>, RecordsError> {
        let mut out = [0.0; N];
        for (o, name) in out.iter_mut().zip(&names) {
            match self.parse::<f64>(name, "a number")? {
                Some(v) => *o = v,
                None => return Ok(None),
            }
        }
        Ok(Some(out))
    }
}

fn each_csv_row<T>(
    path: &Path,
    mut f: impl FnMut(&Row<'_>) -> Result<T, RecordsError>,
) -> Result<Vec<T>, RecordsError> {
    let csv_err = |source| RecordsError::Csv { path: path.to_path_buf(), source };
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_path(path).map_err(csv_err)?;
    let headers = reader.headers().map_err(csv_err)?.clone();
    let mut out = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let row = Row { path, row: i + 1, headers: &headers, record: record.map_err(csv_err)? };
        out.push(f(&row)?);
    }
    Ok(out)
}

fn names<const N: usize>(prefix: &str, suffixes: [&str; N]) -> [String; N] {
    suffixes.map(|s| format!("{prefix}_{s}"))
}

fn read_pairs_csv(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    each_csv_row(path, |r| {
        let size = |side: &str| -> Result<Option<[u32; 2]>, RecordsError> {
            let w = r
                .parse::<u32>(&format!("size_{side}_w"), "an integer")?
                .or(r.parse::<u32>(&format!("size_{side}_0"), "an integer")?);
            let h = r
                .parse::<u32>(&format!("size_{side}_h"), "an integer")?
                .or(r.parse::<u32>(&format!("size_{side}_1"), "an integer")?);
            Ok(w.zip(h).map(|(w, h)| [w, h]))
        };
        let k =
            |side: &str| r.vector(std::array::from_fn::<String, 9, _>(|i| format!("k_{side}_{i}")));
        Ok(PairRecord {
            scene: r.string("scene"),
            index_a: r.parse("index_a", "an integer")?,
            index_b: r.parse("index_b", "an integer")?,
            id_a: r.string("id_a"),
            id_b: r.string("id_b"),
            image_a: r.string("image_a"),
            image_b: r.string("image_b"),
            size_a: size("a")?,
            size_b: size("b")?,
            k_a: k("a")?,
            k_b: k("b")?,
            q: r.vector(names("q", ["w", "x", "y", "z"]))?,
            t: r.vector(names("t", ["x", "y", "z"]))?,
            overlap: r.parse("overlap", "a number")?,
            baseline: r.parse("baseline", "a number")?,
            axis_angle_deg: r.parse("axis_angle_deg", "a number")?,
        })
    })
}

fn read_estimates_csv(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    each_csv_row(path, |r| {
        let method = r
            .string("method")
            .ok_or(RecordsError::MissingColumn { path: path.to_path_buf(), column: "method" })?;
        let failed = match r.cell("failed") {
            Some(v) if v.eq_ignore_ascii_case("true") || v == "1" => true,
            Some(v) if v.eq_ignore_ascii_case("false") || v == "0" => false,
            Some(v) => {
                return Err(RecordsError::Cell {
                    path: path.to_path_buf(),
                    row: r.row,
                    column: "failed".into(),
                    value: v.to_owned(),
                    expected: "true or false",
                });
            }
            None => {
                return Err(RecordsError::MissingColumn {
                    path: path.to_path_buf(),
                    column: "failed",
                });
            }
        };
        Ok(EstimateRecord {
            method,
            id_a: r.string("id_a"),
            id_b: r.string("id_b"),
            image_a: r.string("image_a"),
            image_b: r.string("image_b"),
            q: r.vector(names("q", ["w", "x", "y", "z"]))?,
            t: r.vector(names("t", ["x", "y", "z"]))?,
            q_gt: r.vector(names("q_gt", ["w", "x", "y", "z"]))?,
            t_gt: r.vector(names("t_gt", ["x", "y", "z"]))?,
            roe_deg: r.parse("roe_deg", "a number")?,
            rte_deg: r.parse("rte_deg", "a number")?,
            failed,
            inliers: r.parse("inliers", "an integer")?,
            time_ms: r.parse("time_ms", "a number")?.unwrap_or(0.0),
        })
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn pair() -> PairRecord {
        PairRecord {
            id_a: Some("001".into()),
            id_b: Some("002".into()),
            image_a: Some("a.png".into()),
            image_b: Some("b.png".into()),
            q: Some([1.0, 0.0, 0.0, 0.0]),
            t: Some([1.0, 0.0, 0.0]),
            ..PairRecord::default()
        }
    }

    #[test]
    fn record_errors_and_failures() {
        let est = RelativePose::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.0)),
            &Vector3::new(0.0, 1.0, 0.0),
        )
        .unwrap();
        let r = EstimateRecord::new("cnn:test", &pair(), Some(&est), 2.5);
        assert!((r.roe_deg.unwrap() - 0.1f64.to_degrees()).abs() < 1e-9);
        assert!((r.rte_deg.unwrap() - 90.0).abs() < 1e-9);
        let f = EstimateRecord::new("cnn:test", &pair(), None, 1.0);
        assert!(f.failed && f.q.is_none());
        assert_eq!(f.roe_or_failure(), Some(180.0));
        let no_gt = EstimateRecord::new("cnn:test", &PairRecord::default(), Some(&est), 1.0);
        assert_eq!(no_gt.roe_deg, None);
    }

    #[test]
    fn estimates_round_trip_json_and_csv() {
        let dir = tempfile::tempdir().unwrap();
        let est = RelativePose::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.1, 0.0)),
            &Vector3::new(0.2, 1.0, 0.1),
        )
        .unwrap();
        let records = vec![
            EstimateRecord::new("m", &pair(), Some(&est), 2.5),
            EstimateRecord::new("m", &pair(), None, 1.0),
        ];
        for name in ["e.json", "e.csv"] {
            let p = dir.path().join(name);
            write_estimates(&p, &records).unwrap();
            let back = read_estimates(&p).unwrap();
            assert_eq!(back.len(), 2);
            assert_eq!(back[1], records[1]);
            for (x, y) in back[0].q.unwrap().iter().zip(records[0].q.unwrap()) {
                assert!((x - y).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn reads_pair_lists_json_and_csv() {
        let dir = tempfile::tempdir().unwrap();
        let json = dir.path().join("p.json");
        std::fs::write(&json, r#"[{"scene":"scan1","id_a":"001","id_b":"002","image_a":"a.png","image_b":null,"size_a":[1600,1200],"q":[1,0,0,0],"t":[0,0,1],"overlap":0.5}]"#).unwrap();
        let p = read_pairs(&json).unwrap();
        assert_eq!(p[0].size_a, Some([1600, 1200]));
        assert_eq!(p[0].image_b, None);
        let csv = dir.path().join("p.csv");
        std::fs::write(
            &csv,
            "image_a,image_b,q_w,q_x,q_y,q_z,t_x,t_y,t_z\na.png,b.png,1,0,0,0,0,0,1\nc.png,d.png,,,,,,,\n",
        )
        .unwrap();
        let p = read_pairs(&csv).unwrap();
        assert_eq!(p[0].q, Some([1.0, 0.0, 0.0, 0.0]));
        assert_eq!(p[1].q, None);
        std::fs::write(&csv, "image_a,image_b,q_w\na.png,b.png,x\n").unwrap();
        let err = read_pairs(&csv).unwrap_err();
        assert!(err.to_string().contains("row 1, column q_w"), "{err}");
        let empty = dir.path().join("empty.json");
        std::fs::write(&empty, "[]").unwrap();
        assert!(matches!(read_pairs(&empty), Err(RecordsError::Empty { .. })));
    }

    #[test]
    fn pair_lists_are_written_into_new_folders_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let scene = crate::datasets::dtu::bundled_rig(49).unwrap();
        let pairs = crate::pairs::generate(&scene, &crate::pairs::PairOptions::default()).unwrap();
        for (name, csv) in [("p.json", false), ("p.csv", true)] {
            let out = dir.path().join("new/folder").join(name);
            write_pairs(Some(&out), &pairs, csv).unwrap();
            let back = read_pairs(&out).unwrap();
            assert_eq!(back.len(), pairs.len());
            assert_eq!(back[3].q, Some(pairs[3].q));
            assert_eq!(back[3].id_b.as_deref(), Some(pairs[3].id_b.as_str()));
        }
    }
}
