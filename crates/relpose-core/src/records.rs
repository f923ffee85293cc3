//! Reading pair lists and reading/writing estimate records (docs/FORMATS.md), as JSON arrays
//! or CSV with vectors flattened (`q_w,q_x,q_y,q_z`, `t_x,t_y,t_z`, `q_gt_w..`, `t_gt_x..`,
//! `k_a_0..k_a_8`, `size_a_w,size_a_h`; null is an empty cell). The format is chosen by the
//! file extension: `.csv` is CSV, `.parquet` Parquet ([`parquet`]), anything else JSON; a pair
//! list may also be an hloc `pairs.txt` ([`hloc`]).

pub mod hloc;
mod parquet;
pub use hloc::HlocError;
pub use parquet::MAX_ROWS as MAX_PARQUET_ROWS;

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::atomic::AtomicFile;
use crate::metrics::{self, FAILURE_ERROR_DEG};
use crate::pose::RelativePose;

/// Why a pair list or estimates file could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordsError {
    /// A records file to write has an extension that names no records format.
    #[error(
        "{}: .{extension} names no records format; use .json, .csv or .parquet (or .pq)",
        .path.display()
    )]
    UnknownExtension {
        /// The file.
        path: PathBuf,
        /// Its extension.
        extension: String,
    },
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
    /// The Parquet file is malformed or could not be encoded.
    #[error("{}: {source}", .path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The Parquet library's error.
        #[source]
        source: ::parquet::errors::ParquetError,
    },
    /// A CSV cell could not be parsed.
    #[error("{}:{line}: column {column}: {value:?} is not {expected}", .path.display())]
    Cell {
        /// The file.
        path: PathBuf,
        /// 1-based line of the file.
        line: u64,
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
        /// The column (and, for part of a vector, which of its columns are there).
        column: String,
    },
    /// A record is malformed or holds invalid values (a short CSV row, a zero quaternion, a
    /// non-finite number, an error outside [0, 180]).
    #[error("{}: {location}: {message}", .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Where: `line N` (CSV) or `entry N` (JSON, 1-based, with the view ids).
        location: String,
        /// What is wrong.
        message: String,
    },
    /// The file holds no records.
    #[error("{}: the list is empty", .path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// An hloc pair list could not be read or written.
    #[error(transparent)]
    Hloc(#[from] HlocError),
}

/// Serialises a record's vector (`q`, `t`, `k_a`, `size_a` ...) as a sequence, not as the
/// tuple serde makes of a fixed-size array: the same JSON array, and a list (not a tuple)
/// in the records the Python binding hands out.
fn seq<S: serde::Serializer, T: Serialize, const N: usize>(
    value: &Option<[T; N]>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    match value {
        Some(items) => serializer.collect_seq(items),
        None => serializer.serialize_none(),
    }
}

/// Reads a boolean only from a boolean: the Python binding's deserializer would otherwise
/// take any value's truth (`"false"` as true); JSON's error is unchanged.
fn boolean<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<bool, D::Error> {
    struct Boolean;
    impl serde::de::Visitor<'_> for Boolean {
        type Value = bool;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a boolean")
        }
        fn visit_bool<E: serde::de::Error>(self, v: bool) -> Result<bool, E> {
            Ok(v)
        }
    }
    deserializer.deserialize_any(Boolean)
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
    #[serde(serialize_with = "seq")]
    pub size_a: Option<[u32; 2]>,
    /// Size [w, h] the intrinsics of b are for.
    #[serde(serialize_with = "seq")]
    pub size_b: Option<[u32; 2]>,
    /// Intrinsics of a, row-major.
    #[serde(serialize_with = "seq")]
    pub k_a: Option<[f64; 9]>,
    /// Intrinsics of b, row-major.
    #[serde(serialize_with = "seq")]
    pub k_b: Option<[f64; 9]>,
    /// Ground-truth rotation (w, x, y, z), camera a -> camera b.
    #[serde(serialize_with = "seq")]
    pub q: Option<[f64; 4]>,
    /// Ground-truth unit translation direction.
    #[serde(serialize_with = "seq")]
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
    #[serde(default, serialize_with = "seq")]
    pub q: Option<[f64; 4]>,
    /// Estimated unit translation; null when the method found no pose.
    #[serde(default, serialize_with = "seq")]
    pub t: Option<[f64; 3]>,
    /// Ground-truth rotation, when known.
    #[serde(default, serialize_with = "seq")]
    pub q_gt: Option<[f64; 4]>,
    /// Ground-truth translation, when known.
    #[serde(default, serialize_with = "seq")]
    pub t_gt: Option<[f64; 3]>,
    /// Rotation error in degrees (180 for a failure), when the ground truth is known.
    #[serde(default)]
    pub roe_deg: Option<f64>,
    /// Translation angle error in degrees (180 for a failure), when the ground truth is known.
    #[serde(default)]
    pub rte_deg: Option<f64>,
    /// The method found no pose.
    #[serde(deserialize_with = "boolean")]
    pub failed: bool,
    /// Inlier count of feature-based methods.
    #[serde(default)]
    pub inliers: Option<u64>,
    /// Wall time spent on this pair, ms.
    #[serde(default)]
    pub time_ms: f64,
    /// `features` / `two-stage`: where the pose came from (`matches` or `cnn`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// `features` / `two-stage`: confidence in [0, 1] (docs/FORMATS.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// `features` / `two-stage`: the intrinsics used (`pair_list`, `given`, `shared_focal`,
    /// `none`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<String>,
    /// `features` / `two-stage`, a pose from matches: the K it was solved with for image a,
    /// 3x3 row-major as in pair lists (without intrinsics: the focal length the solver
    /// settled on, at the image centre).
    #[serde(default, skip_serializing_if = "Option::is_none", serialize_with = "seq")]
    pub k_a: Option<[f64; 9]>,
    /// The same for image b.
    #[serde(default, skip_serializing_if = "Option::is_none", serialize_with = "seq")]
    pub k_b: Option<[f64; 9]>,
    /// `features` / `two-stage`, a pose from matches: what the matches leave undetermined
    /// (`none`, `planar`, `pure_rotation`, `focal_unknown`, `not_checked`; docs/FORMATS.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub degeneracy: Option<String>,
    /// `features` / `two-stage`: putative matches of the solved set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matches: Option<u64>,
    /// `features` / `two-stage` with LighterGlue: the mean matching probability over the
    /// inliers of the pose from matches.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub match_score: Option<f64>,
    /// `two-stage`, a pose from matches: the angle between its rotation and the CNN's, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cnn_deg: Option<f64>,
    /// `features` / `two-stage`, a pose from matches: its inliers' median
    /// rotation-compensated parallax, degrees (near 0: the translation is barely determined).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parallax_deg: Option<f64>,
    /// `features` / `two-stage`, a pose from matches: the standard deviation of its rotation
    /// along the worst-determined axis, degrees (the inliers' Gauss-Newton covariance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_sigma_deg: Option<f64>,
    /// The same for its translation direction, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_sigma_deg: Option<f64>,
}

impl EstimateRecord {
    /// The record of `method`'s estimate (or failure, `None`) on `pair`, with errors when the
    /// pair has a ground truth (a valid one, as [`read_pairs`] guarantees).
    pub fn new(
        method: &str,
        pair: &PairRecord,
        estimate: Option<&RelativePose>,
        time_ms: f64,
    ) -> Self {
        Self::from_q_t(method, pair, estimate.map(|p| (p.q_wxyz(), p.t())), time_ms)
    }

    /// [`EstimateRecord::new`] for an estimate given as its `q` (w, x, y, z) and `t`, kept as
    /// given (the Python baselines' poses, already normalised by the core, are recorded
    /// bit for bit). They must be a valid pose ([`RelativePose::from_raw`] accepts them).
    pub fn from_q_t(
        method: &str,
        pair: &PairRecord,
        estimate: Option<([f64; 4], [f64; 3])>,
        time_ms: f64,
    ) -> Self {
        let (q, t) = match estimate {
            Some((q, t)) => (Some(q), Some(t)),
            None => (None, None),
        };
        // An estimate is always a valid pose, so an error here is an invalid ground truth:
        // it is left unscored (never scored as a failure), and writing the record refuses it
        // ([`write_estimates`] checks every record). [`read_pairs`] rejects such pairs.
        let (roe_deg, rte_deg) = match (pair.q, pair.t, q, t) {
            (Some(qg), Some(tg), Some(q), Some(t)) => (
                metrics::rotation_error_deg(q, qg).ok(),
                metrics::translation_angle_error_deg(t, tg).ok(),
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
            failed: q.is_none(),
            inliers: None,
            time_ms,
            source: None,
            confidence: None,
            intrinsics: None,
            k_a: None,
            k_b: None,
            degeneracy: None,
            matches: None,
            match_score: None,
            cnn_deg: None,
            parallax_deg: None,
            rotation_sigma_deg: None,
            translation_sigma_deg: None,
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

/// The format of a pair list or estimates file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// A JSON array of objects.
    Json,
    /// CSV, vectors flattened.
    Csv,
    /// Parquet, the columns of the CSV (docs/FORMATS.md).
    Parquet,
    /// An hloc pair list (`.txt`, pair lists only: [`hloc`]).
    Hloc,
}

impl Format {
    /// The format a path's extension names: `.csv` CSV, `.parquet` / `.pq` Parquet, `.txt` an
    /// hloc pair list, else JSON.
    pub fn from_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("csv") => Self::Csv,
            Some("parquet" | "pq") => Self::Parquet,
            Some("txt") => Self::Hloc,
            _ => Self::Json,
        }
    }
}

impl Format {
    /// The format of a records file to write, by its extension: `.json`, `.csv`, `.parquet` or
    /// `.pq`, and JSON for a path without one (`/dev/stdout`). Any other extension is an
    /// error, so that `estimates.txt` is not silently JSON.
    pub fn for_output(path: &Path) -> Result<Self, RecordsError> {
        match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()) {
            None => Ok(Self::Json),
            Some(e) if ["json", "csv", "parquet", "pq"].contains(&e.as_str()) => {
                Ok(Self::from_path(path))
            }
            Some(extension) => {
                Err(RecordsError::UnknownExtension { path: path.to_path_buf(), extension })
            }
        }
    }
}

fn is_csv(path: &Path) -> bool {
    Format::from_path(path) == Format::Csv
}

pub(crate) fn read_text(path: &Path) -> Result<String, RecordsError> {
    let text = crate::io::read_text_bounded(path)
        .map_err(|source| RecordsError::Io { path: path.to_path_buf(), source })?;
    // A UTF-8 byte-order mark (as some editors and spreadsheet exports write) is not content.
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_owned(),
        None => text,
    })
}

/// Checks a vector that must be normalisable (a rotation or a direction).
fn check_unit<const N: usize>(
    field: &str,
    what: &'static str,
    v: &Option<[f64; N]>,
) -> Result<(), String> {
    match v {
        Some(v) => crate::pose::normalized(what, *v)
            .map(|_| ())
            .map_err(|e| format!("{field} is not a valid {what}: {e}")),
        None => Ok(()),
    }
}

fn check_finite(field: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{field} has the non-finite value {v}")),
        None => Ok(()),
    }
}

fn check_angle(field: &str, v: Option<f64>) -> Result<(), String> {
    match v {
        Some(v) if !(0.0..=FAILURE_ERROR_DEG).contains(&v) => {
            Err(format!("{field} {v} is not an angle in [0, 180]"))
        }
        _ => Ok(()),
    }
}

/// Checks that the `k_a` / `k_b` a record holds are finite.
fn check_intrinsics(k_a: &Option<[f64; 9]>, k_b: &Option<[f64; 9]>) -> Result<(), String> {
    for (field, k) in [("k_a", k_a), ("k_b", k_b)] {
        check_finite(field, k.as_ref().map_or(&[][..], |k| &k[..]))?;
    }
    Ok(())
}

impl PairRecord {
    /// Checks the values a pair list may hold: the ground truth `q` (a nonzero quaternion)
    /// and `t` (a nonzero direction), finite intrinsics, positive sizes, an overlap in [0, 1],
    /// a finite non-negative baseline and axis angle. The error says which field is wrong.
    pub fn check(&self) -> Result<(), String> {
        check_unit("q", "quaternion", &self.q)?;
        check_unit("t", "translation direction", &self.t)?;
        if let (Some(a), Some(b)) = (self.index_a, self.index_b)
            && a == b
            && self.image_a == self.image_b
        {
            return Err(format!(
                "index_a and index_b are both {a}: a pair of one view with itself"
            ));
        }
        check_intrinsics(&self.k_a, &self.k_b)?;
        for (field, size) in [("size_a", self.size_a), ("size_b", self.size_b)] {
            if let Some([w, h]) = size.filter(|[w, h]| *w == 0 || *h == 0) {
                return Err(format!("{field} [{w}, {h}] is not a positive image size"));
            }
        }
        if let Some(o) = self.overlap.filter(|o| !(0.0..=1.0).contains(o)) {
            return Err(format!("overlap {o} is not in [0, 1]"));
        }
        if let Some(b) = self.baseline.filter(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(format!("baseline {b} is not a finite distance"));
        }
        check_angle("axis_angle_deg", self.axis_angle_deg)
    }
}

impl EstimateRecord {
    /// Checks a record: estimate and ground truth normalisable where given, errors in
    /// [0, 180], a finite non-negative time, an estimate unless `failed`, and errors where
    /// the ground truth is known. The error says which field is wrong.
    pub fn check(&self) -> Result<(), String> {
        check_unit("q", "quaternion", &self.q)?;
        check_unit("t", "translation direction", &self.t)?;
        check_unit("q_gt", "quaternion", &self.q_gt)?;
        check_unit("t_gt", "translation direction", &self.t_gt)?;
        check_angle("roe_deg", self.roe_deg)?;
        check_angle("rte_deg", self.rte_deg)?;
        if !(self.time_ms.is_finite() && self.time_ms >= 0.0) {
            return Err(format!("time_ms {} is not a finite duration", self.time_ms));
        }
        if let Some(c) = self.confidence
            && !(0.0..=1.0).contains(&c)
        {
            return Err(format!("confidence {c} is not in [0, 1]"));
        }
        if let Some(p) = self.match_score
            && !(0.0..=1.0).contains(&p)
        {
            return Err(format!("match_score {p} is not in [0, 1]"));
        }
        check_angle("cnn_deg", self.cnn_deg)?;
        check_angle("parallax_deg", self.parallax_deg)?;
        check_angle("rotation_sigma_deg", self.rotation_sigma_deg)?;
        check_angle("translation_sigma_deg", self.translation_sigma_deg)?;
        check_intrinsics(&self.k_a, &self.k_b)?;
        if let Some(d) = &self.degeneracy
            && !crate::estimate::two_stage::PoseDegeneracy::ALL.iter().any(|k| k.name() == d)
        {
            return Err(format!(
                "degeneracy '{d}' is not one of none, planar, pure_rotation, focal_unknown, \
                 not_checked"
            ));
        }
        if !self.failed && (self.q.is_none() || self.t.is_none()) {
            return Err("failed is false but q or t is null".into());
        }
        if !self.failed
            && self.q_gt.is_some()
            && self.t_gt.is_some()
            && (self.roe_deg.is_none() || self.rte_deg.is_none())
        {
            return Err("has q_gt and t_gt but roe_deg or rte_deg is null".into());
        }
        Ok(())
    }
}

/// Where JSON entry `i` (0-based) is, for errors: `entry N (id_a-id_b)`.
fn entry_location(i: usize, id_a: &Option<String>, id_b: &Option<String>) -> String {
    match (id_a, id_b) {
        (Some(a), Some(b)) => format!("entry {} ({a}-{b})", i + 1),
        _ => format!("entry {}", i + 1),
    }
}

/// Reads a pair list (JSON array, or CSV, Parquet or an hloc `.txt` by extension). An empty list
/// is an error, and so is an entry that [`PairRecord::check`] refuses (named by its CSV line or
/// JSON entry).
pub fn read_pairs(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    let pairs = if is_csv(path) {
        read_pairs_csv(path)?
    } else if Format::from_path(path) == Format::Parquet {
        parquet::read_pairs(path)?
    } else if Format::from_path(path) == Format::Hloc {
        hloc::read(path)?
    } else {
        let pairs: Vec<PairRecord> = serde_json::from_str(&read_text(path)?)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        for (i, p) in pairs.iter().enumerate() {
            p.check().map_err(|message| RecordsError::Invalid {
                path: path.to_path_buf(),
                location: entry_location(i, &p.id_a, &p.id_b),
                message,
            })?;
        }
        pairs
    };
    if pairs.is_empty() {
        return Err(RecordsError::Empty { path: path.to_path_buf() });
    }
    Ok(pairs)
}

/// Reads estimate records (JSON array, or CSV or Parquet by extension); each must pass
/// [`EstimateRecord::check`].
pub fn read_estimates(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    let records = if is_csv(path) {
        read_estimates_csv(path)?
    } else if Format::from_path(path) == Format::Parquet {
        parquet::read_estimates(path)?
    } else {
        let records: Vec<EstimateRecord> = serde_json::from_str(&read_text(path)?)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        check_estimates(path, &records)?;
        records
    };
    if records.is_empty() {
        return Err(RecordsError::Empty { path: path.to_path_buf() });
    }
    Ok(records)
}

/// Checks every record with [`EstimateRecord::check`], naming the first bad one.
fn check_estimates(path: &Path, records: &[EstimateRecord]) -> Result<(), RecordsError> {
    for (i, r) in records.iter().enumerate() {
        r.check().map_err(|message| RecordsError::Invalid {
            path: path.to_path_buf(),
            location: entry_location(i, &r.id_a, &r.id_b),
            message,
        })?;
    }
    Ok(())
}

/// Writes estimate records (JSON array, or CSV or Parquet by extension), atomically: the file is
/// replaced only once complete ([`crate::atomic`]); its parent folders are created. Records that
/// [`EstimateRecord::check`] refuses are an error (nothing is written), so that no NaN is
/// written as null and no invalid ground truth as a score.
pub fn write_estimates(path: &Path, records: &[EstimateRecord]) -> Result<(), RecordsError> {
    let io = |source| RecordsError::Io { path: path.to_path_buf(), source };
    // Checked before the file (and its folders) is created.
    let format = checked_format(path, records)?;
    let mut file = AtomicFile::create(path).map_err(io)?;
    write_checked(&mut file, path, format, records)?;
    file.commit().map_err(io)
}

/// [`write_estimates`] into a file being written (one of a [`crate::atomic::FileSet`]), in the
/// format its path names; the caller commits it.
pub fn write_estimates_into(
    file: &mut AtomicFile,
    records: &[EstimateRecord],
) -> Result<(), RecordsError> {
    let path = file.path().to_path_buf();
    let format = checked_format(&path, records)?;
    write_checked(file, &path, format, records)
}

/// Estimate records as `format` writes them (the bytes of the file [`write_estimates`] would
/// write; `label` names the destination in errors), for standard output or a destination whose
/// name gives no format. The same checks as [`write_estimates`].
pub fn estimates_bytes(
    label: &Path,
    records: &[EstimateRecord],
    format: Format,
) -> Result<Vec<u8>, RecordsError> {
    if format == Format::Hloc {
        return Err(RecordsError::Io {
            path: label.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "an hloc list holds pairs, not estimates",
            ),
        });
    }
    check_estimates(label, records)?;
    let mut bytes = Vec::new();
    write_checked(&mut bytes, label, format, records)?;
    Ok(bytes)
}

/// The format `path` names for output, once every record has passed its check.
fn checked_format(path: &Path, records: &[EstimateRecord]) -> Result<Format, RecordsError> {
    let format = Format::for_output(path)?;
    check_estimates(path, records)?;
    Ok(format)
}

/// Writes records [`checked_format`] passed, in `format`, into `file` (for `path`).
fn write_checked(
    file: &mut dyn Write,
    path: &Path,
    format: Format,
    records: &[EstimateRecord],
) -> Result<(), RecordsError> {
    let io = |source| RecordsError::Io { path: path.to_path_buf(), source };
    if format == Format::Parquet {
        let bytes = parquet::estimates_bytes(records)
            .map_err(|source| RecordsError::Parquet { path: path.to_path_buf(), source })?;
        file.write_all(&bytes).map_err(io)?;
    } else if format == Format::Csv {
        let mut w = csv::Writer::from_writer(&mut *file);
        let csv_err = |source| RecordsError::Csv { path: path.to_path_buf(), source };
        w.write_record(ESTIMATE_COLUMNS).map_err(csv_err)?;
        for r in records {
            w.write_record(estimate_row(r)).map_err(csv_err)?;
        }
        w.flush().map_err(io)?;
    } else {
        serde_json::to_writer_pretty(&mut *file, records)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        writeln!(file).map_err(io)?;
    }
    Ok(())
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

impl From<&crate::pairs::Pair> for PairRecord {
    fn from(p: &crate::pairs::Pair) -> Self {
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        Self {
            scene: Some(p.scene.clone()),
            index_a: Some(p.index_a),
            index_b: Some(p.index_b),
            id_a: Some(p.id_a.clone()),
            id_b: Some(p.id_b.clone()),
            image_a: path(&p.image_a),
            image_b: path(&p.image_b),
            size_a: Some(p.size_a),
            size_b: Some(p.size_b),
            k_a: Some(p.k_a),
            k_b: Some(p.k_b),
            q: Some(p.q),
            t: Some(p.t),
            overlap: Some(p.overlap),
            baseline: Some(p.baseline),
            axis_angle_deg: Some(p.axis_angle_deg),
        }
    }
}

fn pair_row(r: &PairRecord) -> Vec<String> {
    let mut row = vec![opt(&r.scene), opt(&r.index_a), opt(&r.index_b), opt(&r.id_a), opt(&r.id_b)];
    row.extend([opt(&r.image_a), opt(&r.image_b)]);
    for size in [r.size_a, r.size_b] {
        match size {
            Some(s) => row.extend(s.iter().map(u32::to_string)),
            None => row.extend([String::new(), String::new()]),
        }
    }
    row.extend(vec_cells(&r.k_a));
    row.extend(vec_cells(&r.k_b));
    row.extend(vec_cells(&r.q));
    row.extend(vec_cells(&r.t));
    row.extend([opt(&r.overlap), opt(&r.baseline), opt(&r.axis_angle_deg)]);
    row
}

/// Writes a generated pair list in `format` to `out` (a file, written atomically with its
/// parent folders created, or standard output when `None`), in the format [`read_pairs`] reads back.
pub fn write_pairs(
    out: Option<&Path>,
    pairs: &[crate::pairs::Pair],
    format: Format,
) -> Result<(), RecordsError> {
    let records: Vec<PairRecord> = pairs.iter().map(PairRecord::from).collect();
    write_pair_records(out, &records, format)
}

/// Writes a pair list (entries with any fields, e.g. retrieval candidates without ground truth)
/// as [`write_pairs`] does; null fields are `null` in JSON, empty cells in CSV, nulls in Parquet.
pub fn write_pair_records(
    out: Option<&Path>,
    pairs: &[PairRecord],
    format: Format,
) -> Result<(), RecordsError> {
    let label = out.map_or_else(|| PathBuf::from("<stdout>"), Path::to_path_buf);
    let io = |source| RecordsError::Io { path: label.clone(), source };
    if format == Format::Hloc {
        hloc::check(&label, pairs)?;
    }
    let mut file = out.map(AtomicFile::create).transpose().map_err(io)?;
    let mut stdout = std::io::stdout().lock();
    let writer: &mut dyn Write = match &mut file {
        Some(f) => f,
        None => &mut stdout,
    };
    match format {
        Format::Csv => {
            let mut w = csv::Writer::from_writer(writer);
            let csv_err = |source| RecordsError::Csv { path: label.clone(), source };
            w.write_record(pair_columns()).map_err(csv_err)?;
            for r in pairs {
                w.write_record(pair_row(r)).map_err(csv_err)?;
            }
            w.flush().map_err(io)?;
        }
        Format::Parquet => {
            let bytes = parquet::pairs_bytes(pairs)
                .map_err(|source| RecordsError::Parquet { path: label.clone(), source })?;
            writer.write_all(&bytes).and_then(|()| writer.flush()).map_err(io)?;
        }
        Format::Json => {
            serde_json::to_writer_pretty(&mut *writer, pairs)
                .map_err(|source| RecordsError::Json { path: label.clone(), source })?;
            writeln!(writer).and_then(|()| writer.flush()).map_err(io)?;
        }
        Format::Hloc => hloc::write(writer, pairs).map_err(io)?,
    }
    match file {
        Some(f) => f.commit().map_err(io),
        None => Ok(()),
    }
}

/// The columns of the estimates CSV, in order (as `relpose.baselines.records` writes them).
pub const ESTIMATE_COLUMNS: [&str; 52] = [
    "method",
    "id_a",
    "id_b",
    "image_a",
    "image_b",
    "q_w",
    "q_x",
    "q_y",
    "q_z",
    "t_x",
    "t_y",
    "t_z",
    "q_gt_w",
    "q_gt_x",
    "q_gt_y",
    "q_gt_z",
    "t_gt_x",
    "t_gt_y",
    "t_gt_z",
    "roe_deg",
    "rte_deg",
    "failed",
    "inliers",
    "time_ms",
    "source",
    "confidence",
    "intrinsics",
    "k_a_0",
    "k_a_1",
    "k_a_2",
    "k_a_3",
    "k_a_4",
    "k_a_5",
    "k_a_6",
    "k_a_7",
    "k_a_8",
    "k_b_0",
    "k_b_1",
    "k_b_2",
    "k_b_3",
    "k_b_4",
    "k_b_5",
    "k_b_6",
    "k_b_7",
    "k_b_8",
    "degeneracy",
    "matches",
    "match_score",
    "cnn_deg",
    "parallax_deg",
    "rotation_sigma_deg",
    "translation_sigma_deg",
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
        opt(&r.source),
        opt(&r.confidence),
        opt(&r.intrinsics),
    ]);
    row.extend(vec_cells(&r.k_a));
    row.extend(vec_cells(&r.k_b));
    row.extend([
        opt(&r.degeneracy),
        opt(&r.matches),
        opt(&r.match_score),
        opt(&r.cnn_deg),
        opt(&r.parallax_deg),
        opt(&r.rotation_sigma_deg),
        opt(&r.translation_sigma_deg),
    ]);
    row
}

/// A CSV row with named access.
struct Row<'a> {
    path: &'a Path,
    line: u64,
    headers: &'a csv::StringRecord,
    record: csv::StringRecord,
}

impl Row<'_> {
    fn column(&self, column: &str) -> Option<usize> {
        self.headers.iter().position(|h| h.trim() == column)
    }

    fn cell(&self, column: &str) -> Option<&str> {
        let i = self.column(column)?;
        self.record.get(i).map(str::trim).filter(|s| !s.is_empty())
    }

    fn string(&self, column: &str) -> Option<String> {
        self.cell(column).map(str::to_owned)
    }

    fn invalid(&self, message: String) -> RecordsError {
        RecordsError::Invalid {
            path: self.path.to_path_buf(),
            location: format!("line {}", self.line),
            message,
        }
    }

    fn cell_error(&self, column: &str, value: &str, expected: &'static str) -> RecordsError {
        RecordsError::Cell {
            path: self.path.to_path_buf(),
            line: self.line,
            column: column.to_owned(),
            value: value.to_owned(),
            expected,
        }
    }

    fn parse<T: std::str::FromStr>(
        &self,
        column: &str,
        expected: &'static str,
    ) -> Result<Option<T>, RecordsError> {
        match self.cell(column) {
            None => Ok(None),
            Some(v) => v.parse::<T>().map(Some).map_err(|_| self.cell_error(column, v, expected)),
        }
    }

    /// A number cell: must be finite ("nan" and "inf" parse as numbers but are no values).
    fn number(&self, column: &str) -> Result<Option<f64>, RecordsError> {
        match self.parse::<f64>(column, "a finite number")? {
            Some(v) if !v.is_finite() => Err(self.cell_error(
                column,
                self.cell(column).unwrap_or_default(),
                "a finite number",
            )),
            v => Ok(v),
        }
    }

    /// A vector flattened into columns: all cells set, or all empty (null). Part of the
    /// columns in the header, or part of the cells set, is an error.
    /// `k_{side}_0..k_{side}_8`: a 3x3 K, row-major.
    fn intrinsics(&self, side: &str) -> Result<Option<[f64; 9]>, RecordsError> {
        self.vector(std::array::from_fn(|i| format!("k_{side}_{i}")))
    }

    fn vector<const N: usize>(&self, names: [String; N]) -> Result<Option<[f64; N]>, RecordsError> {
        flattened_vector(
            self.path,
            "header",
            &names,
            |n| self.column(n).is_some(),
            |n| self.number(n),
            |m| self.invalid(m),
        )
    }
}

/// A vector flattened into the columns `names` of a CSV or Parquet row: `None` when the file
/// has none of them or every cell is empty; part of the columns in the file (`what` names
/// where they are listed), or part of the cells set, is an error.
fn flattened_vector<const N: usize>(
    path: &Path,
    what: &str,
    names: &[String; N],
    has_column: impl Fn(&str) -> bool,
    number: impl Fn(&str) -> Result<Option<f64>, RecordsError>,
    invalid: impl Fn(String) -> RecordsError,
) -> Result<Option<[f64; N]>, RecordsError> {
    let present = names.iter().filter(|n| has_column(n)).count();
    if present == 0 {
        return Ok(None);
    }
    if present < N {
        let missing: Vec<&str> =
            names.iter().filter(|n| !has_column(n)).map(String::as_str).collect();
        return Err(RecordsError::MissingColumn {
            path: path.to_path_buf(),
            column: format!(
                "{} (the {what} has the other columns of {})",
                missing.join(", "),
                names.join(",")
            ),
        });
    }
    let values = names.iter().map(|n| number(n)).collect::<Result<Vec<_>, _>>()?;
    if values.iter().all(Option::is_none) {
        return Ok(None);
    }
    let mut out = [0.0; N];
    for ((o, v), name) in out.iter_mut().zip(&values).zip(names) {
        *o = v.ok_or_else(|| {
            invalid(format!("{name} is empty but other columns of {} are set", names.join(",")))
        })?;
    }
    Ok(Some(out))
}

fn each_csv_row<T>(
    path: &Path,
    mut f: impl FnMut(&Row<'_>) -> Result<T, RecordsError>,
) -> Result<Vec<T>, RecordsError> {
    let csv_err = |source| RecordsError::Csv { path: path.to_path_buf(), source };
    let text = read_text(path)?;
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_reader(text.as_bytes());
    let headers = reader.headers().map_err(csv_err)?.clone();
    let mut out = Vec::new();
    for record in reader.records() {
        let record = record.map_err(csv_err)?;
        let line = record.position().map_or(0, csv::Position::line);
        let row = Row { path, line, headers: &headers, record };
        if row.record.len() != headers.len() {
            return Err(row.invalid(format!(
                "has {} cells but the header has {} columns",
                row.record.len(),
                headers.len()
            )));
        }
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
            match (w, h) {
                (Some(w), Some(h)) => Ok(Some([w, h])),
                (None, None) => Ok(None),
                _ => Err(r.invalid(format!("size_{side} has a width or a height but not both"))),
            }
        };
        let pair = PairRecord {
            scene: r.string("scene"),
            index_a: r.parse("index_a", "an integer")?,
            index_b: r.parse("index_b", "an integer")?,
            id_a: r.string("id_a"),
            id_b: r.string("id_b"),
            image_a: r.string("image_a"),
            image_b: r.string("image_b"),
            size_a: size("a")?,
            size_b: size("b")?,
            k_a: r.intrinsics("a")?,
            k_b: r.intrinsics("b")?,
            q: r.vector(names("q", ["w", "x", "y", "z"]))?,
            t: r.vector(names("t", ["x", "y", "z"]))?,
            overlap: r.number("overlap")?,
            baseline: r.number("baseline")?,
            axis_angle_deg: r.number("axis_angle_deg")?,
        };
        pair.check().map_err(|message| r.invalid(message))?;
        Ok(pair)
    })
}

fn read_estimates_csv(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    each_csv_row(path, |r| {
        let method = r.string("method").ok_or_else(|| match r.column("method") {
            Some(_) => r.invalid("the method is empty".into()),
            None => {
                RecordsError::MissingColumn { path: path.to_path_buf(), column: "method".into() }
            }
        })?;
        let failed = match r.cell("failed") {
            Some(v) if v.eq_ignore_ascii_case("true") || v == "1" => true,
            Some(v) if v.eq_ignore_ascii_case("false") || v == "0" => false,
            Some(v) => return Err(r.cell_error("failed", v, "true or false")),
            None if r.column("failed").is_some() => {
                return Err(r.invalid("failed is empty, expected true or false".into()));
            }
            None => {
                return Err(RecordsError::MissingColumn {
                    path: path.to_path_buf(),
                    column: "failed".into(),
                });
            }
        };
        let record = EstimateRecord {
            method,
            id_a: r.string("id_a"),
            id_b: r.string("id_b"),
            image_a: r.string("image_a"),
            image_b: r.string("image_b"),
            q: r.vector(names("q", ["w", "x", "y", "z"]))?,
            t: r.vector(names("t", ["x", "y", "z"]))?,
            q_gt: r.vector(names("q_gt", ["w", "x", "y", "z"]))?,
            t_gt: r.vector(names("t_gt", ["x", "y", "z"]))?,
            roe_deg: r.number("roe_deg")?,
            rte_deg: r.number("rte_deg")?,
            failed,
            inliers: r.parse("inliers", "an integer")?,
            time_ms: r.number("time_ms")?.unwrap_or(0.0),
            source: r.string("source"),
            confidence: r.number("confidence")?,
            intrinsics: r.string("intrinsics"),
            k_a: r.intrinsics("a")?,
            k_b: r.intrinsics("b")?,
            degeneracy: r.string("degeneracy"),
            matches: r.parse("matches", "an integer")?,
            match_score: r.number("match_score")?,
            cnn_deg: r.number("cnn_deg")?,
            parallax_deg: r.number("parallax_deg")?,
            rotation_sigma_deg: r.number("rotation_sigma_deg")?,
            translation_sigma_deg: r.number("translation_sigma_deg")?,
        };
        record.check().map_err(|message| r.invalid(message))?;
        Ok(record)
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
        // A pair of one view with itself is refused; a reversed pair is a pair (b to a).
        let same = PairRecord { index_a: Some(3), index_b: Some(3), ..pair() };
        let same = PairRecord { image_b: same.image_a.clone(), ..same };
        assert!(same.check().unwrap_err().contains("both 3: a pair of one view with itself"));
        assert!(PairRecord { index_a: Some(5), index_b: Some(2), ..pair() }.check().is_ok());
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
        std::fs::write(&csv, "image_a,image_b,q_w,q_x,q_y,q_z\na.png,b.png,x,0,0,0\n").unwrap();
        let err = read_pairs(&csv).unwrap_err();
        assert!(err.to_string().contains("p.csv:2: column q_w"), "{err}");
        let empty = dir.path().join("empty.json");
        std::fs::write(&empty, "[]").unwrap();
        assert!(matches!(read_pairs(&empty), Err(RecordsError::Empty { .. })));
        // a UTF-8 byte-order mark before JSON or a CSV header is not content
        let bom = dir.path().join("bom.json");
        std::fs::write(&bom, "\u{feff}[{\"image_a\":\"a.png\",\"image_b\":\"b.png\"}]").unwrap();
        assert_eq!(read_pairs(&bom).unwrap()[0].image_a.as_deref(), Some("a.png"));
        let bom = dir.path().join("bom.csv");
        std::fs::write(&bom, "\u{feff}image_a,image_b\na.png,b.png\n").unwrap();
        assert_eq!(read_pairs(&bom).unwrap()[0].image_b.as_deref(), Some("b.png"));
    }

    const HEADER: &str = "image_a,image_b,q_w,q_x,q_y,q_z,t_x,t_y,t_z";

    fn csv_error(dir: &Path, text: &str) -> String {
        let p = dir.join("p.csv");
        std::fs::write(&p, text).unwrap();
        read_pairs(&p).unwrap_err().to_string()
    }

    #[test]
    fn non_finite_and_partial_csv_cells_are_rejected_with_the_line() {
        let d = tempfile::tempdir().unwrap();
        let good = "a.png,b.png,1,0,0,0,0,0,1";
        for bad in ["nan", "NaN", "inf", "-inf", "1e999"] {
            let text = format!("{HEADER}\n{good}\nc.png,d.png,1,0,{bad},0,0,0,1\n");
            let msg = csv_error(d.path(), &text);
            assert!(msg.contains("p.csv:3: column q_y") && msg.contains("finite"), "{bad}: {msg}");
        }
        // A header without q_z: the ground truth is not silently dropped.
        let msg = csv_error(d.path(), "image_a,image_b,q_w,q_x,q_y,t_x,t_y,t_z\na,b,1,0,0,0,0,1\n");
        assert!(msg.contains("no column q_z"), "{msg}");
        // A short row loses nothing silently either.
        let msg = csv_error(d.path(), &format!("{HEADER}\n{good}\na.png,b.png,1,0,0,0\n"));
        assert!(
            msg.contains("p.csv: line 3") && msg.contains("6 cells") && msg.contains("9"),
            "{msg}"
        );
        // Part of a vector set.
        let msg = csv_error(d.path(), &format!("{HEADER}\na.png,b.png,1,0,0,,0,0,1\n"));
        assert!(msg.contains("line 2") && msg.contains("q_z is empty"), "{msg}");
        // Invalid ground truth: zero quaternion, zero direction.
        let msg = csv_error(d.path(), &format!("{HEADER}\na.png,b.png,0,0,0,0,0,0,1\n"));
        assert!(msg.contains("line 2") && msg.contains("q is not a valid quaternion"), "{msg}");
        let msg = csv_error(d.path(), &format!("{HEADER}\na.png,b.png,1,0,0,0,0,0,0\n"));
        assert!(msg.contains("line 2") && msg.contains("t is not a valid"), "{msg}");
        let msg = csv_error(d.path(), "image_a,image_b,size_a_w\na.png,b.png,10\n");
        assert!(msg.contains("line 2") && msg.contains("size_a"), "{msg}");
        // Huge but valid values are read (the metrics normalise them safely).
        let p = d.path().join("p.csv");
        std::fs::write(&p, format!("{HEADER}\na.png,b.png,1e308,1e308,0,0,0,0,1\n")).unwrap();
        assert_eq!(read_pairs(&p).unwrap()[0].q, Some([1e308, 1e308, 0.0, 0.0]));
    }

    #[test]
    fn invalid_json_ground_truth_is_rejected_with_the_entry() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("p.json");
        let entry = |q: &str, t: &str| {
            format!(
                r#"{{"id_a":"001","id_b":"002","image_a":"a.png","image_b":"b.png","q":{q},"t":{t}}}"#
            )
        };
        let write =
            |entries: &[String]| std::fs::write(&p, format!("[{}]", entries.join(","))).unwrap();
        write(&[entry("[1,0,0,0]", "[0,0,1]"), entry("[0,0,0,0]", "[0,0,1]")]);
        let msg = read_pairs(&p).unwrap_err().to_string();
        assert!(
            msg.contains("entry 2 (001-002)") && msg.contains("q is not a valid quaternion"),
            "{msg}"
        );
        write(&[entry("[1,0,0,0]", "[0,0,0]")]);
        assert!(read_pairs(&p).unwrap_err().to_string().contains("t is not a valid"));
        // JSON cannot spell NaN or infinity; a number beyond f64 is an error too.
        for bad in ["NaN", "1e999", "Infinity"] {
            write(&[entry(&format!("[1,0,{bad},0]"), "[0,0,1]")]);
            assert!(read_pairs(&p).is_err(), "{bad}");
        }
        std::fs::write(&p, r#"[{"overlap": 1.5}]"#).unwrap();
        assert!(read_pairs(&p).unwrap_err().to_string().contains("overlap 1.5"));
    }

    #[test]
    fn invalid_ground_truth_is_never_scored() {
        let est = RelativePose::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.0)),
            &Vector3::new(0.0, 1.0, 0.0),
        )
        .unwrap();
        // Zero quaternion: neither 180 nor any other score, and writing refuses it.
        let zero = PairRecord { q: Some([0.0; 4]), ..pair() };
        let r = EstimateRecord::new("m", &zero, Some(&est), 1.0);
        assert_eq!((r.roe_deg, r.failed), (None, false));
        let d = tempfile::tempdir().unwrap();
        let err = write_estimates(&d.path().join("e.json"), &[r]).unwrap_err().to_string();
        assert!(err.contains("entry 1 (001-002)") && err.contains("q_gt"), "{err}");
        assert!(!d.path().join("e.json").exists());
        // Huge quaternion: scored with its true angle (the estimate's 5.7 degrees), not 0.
        let huge = PairRecord { q: Some([1e308, 0.0, 0.0, 0.0]), ..pair() };
        let r = EstimateRecord::new("m", &huge, Some(&est), 1.0);
        assert!((r.roe_deg.unwrap() - 0.1f64.to_degrees()).abs() < 1e-9, "{:?}", r.roe_deg);
        let huge90 = PairRecord { q: Some([1e308, 1e308, 0.0, 0.0]), ..pair() };
        let r = EstimateRecord::new("m", &huge90, Some(&est), 1.0);
        let expected = metrics::rotation_error_deg(est.q_wxyz(), [1.0, 1.0, 0.0, 0.0]).unwrap();
        assert!((r.roe_deg.unwrap() - expected).abs() < 1e-9 && expected > 80.0);
    }

    #[test]
    fn estimates_with_non_finite_values_are_neither_written_nor_read() {
        let d = tempfile::tempdir().unwrap();
        let est =
            RelativePose::new(UnitQuaternion::identity(), &Vector3::new(0.0, 0.0, 1.0)).unwrap();
        let good = EstimateRecord::new("m", &pair(), Some(&est), 1.0);
        for (name, bad) in [
            ("time", EstimateRecord { time_ms: f64::NAN, ..good.clone() }),
            ("roe", EstimateRecord { roe_deg: Some(f64::INFINITY), ..good.clone() }),
            ("q", EstimateRecord { q: Some([f64::NAN, 0.0, 0.0, 1.0]), ..good.clone() }),
            ("no errors", EstimateRecord { roe_deg: None, ..good.clone() }),
            ("no q", EstimateRecord { q: None, ..good.clone() }),
            ("confidence", EstimateRecord { confidence: Some(1.5), ..good.clone() }),
        ] {
            for file in ["e.json", "e.csv", "e.parquet"] {
                let p = d.path().join(file);
                assert!(
                    write_estimates(&p, &[good.clone(), bad.clone()]).is_err(),
                    "{name} {file}"
                );
                assert!(!p.exists(), "{name} {file}");
            }
        }
        // Hand-made files with such values are refused on reading, with the line (CSV); files
        // without the last three (optional) columns, as written before they existed, read.
        let p = d.path().join("e.csv");
        let row = "m,001,002,a.png,b.png,1,0,0,0,0,0,1,1,0,0,0,1,0,0,0,nan,false,,1";
        std::fs::write(&p, format!("{}\n{row}\n", ESTIMATE_COLUMNS[..24].join(","))).unwrap();
        let msg = read_estimates(&p).unwrap_err().to_string();
        assert!(msg.contains("e.csv:2: column rte_deg"), "{msg}");
        std::fs::write(
            &p,
            format!("{}\n{}\n", ESTIMATE_COLUMNS[..24].join(","), row.replace("nan", "90")),
        )
        .unwrap();
        assert_eq!(read_estimates(&p).unwrap()[0].rte_deg, Some(90.0));
        let p = d.path().join("e.json");
        let mut v = serde_json::to_value([&good]).unwrap();
        v[0]["roe_deg"] = serde_json::json!(200.0);
        std::fs::write(&p, v.to_string()).unwrap();
        let msg = read_estimates(&p).unwrap_err().to_string();
        assert!(msg.contains("entry 1") && msg.contains("roe_deg 200"), "{msg}");
    }

    #[test]
    fn oversized_files_are_refused_without_reading_them_whole() {
        let d = tempfile::tempdir().unwrap();
        // JSON, and an hloc list (its own reader, the same bound).
        for name in ["big.json", "big.txt"] {
            let p = d.path().join(name);
            let f = std::fs::File::create(&p).unwrap();
            f.set_len(crate::io::DEFAULT_MAX_FILE_BYTES + 1).unwrap();
            // A regular file over the limit fails on its size, before any byte is read.
            let msg = read_pairs(&p).unwrap_err().to_string();
            assert!(msg.contains("bytes") && !msg.contains("NUL"), "{name}: {msg}");
        }
    }

    #[test]
    fn pair_lists_are_written_into_new_folders_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let scene = crate::datasets::dtu::bundled_rig(49).unwrap();
        let pairs =
            crate::pairs::generate(&scene, &crate::pairs::PairOptions::default()).unwrap().pairs;
        let mut read = Vec::new();
        for (name, format) in
            [("p.json", Format::Json), ("p.csv", Format::Csv), ("p.parquet", Format::Parquet)]
        {
            let out = dir.path().join("new/folder").join(name);
            write_pairs(Some(&out), &pairs, format).unwrap();
            let back = read_pairs(&out).unwrap();
            assert_eq!(back.len(), pairs.len());
            assert_eq!(back[3].q, Some(pairs[3].q));
            assert_eq!(back[3].id_b.as_deref(), Some(pairs[3].id_b.as_str()));
            read.push(back);
        }
        // The three formats hold the same list.
        assert!(read.windows(2).all(|w| w[0] == w[1]));
    }
}
