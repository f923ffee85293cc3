//! What `Estimator(method=...)` adds to the CNN: the `PoseEstimate` result (a `RelativePose`
//! with its estimate record: source, confidence, intrinsics), K arguments, and the pair-list
//! run of `Estimator.estimate_pairs`. The work is the core's (`estimate::single`,
//! `estimate::two_stage`, `estimate::intrinsics`).

use std::path::PathBuf;

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PySequence;
use relpose_core::RelativePose;
use relpose_core::estimate::intrinsics::k_from_params;
use relpose_core::nalgebra::Matrix3;
use relpose_core::records::{EstimateRecord, PairRecord};

use crate::errors::{Class, to_pyerr};
use crate::pose::PyRelativePose;
use crate::records::{records_from_py, to_py};

/// A `RelativePose` with its estimate record: which method made it, where the pose came
/// from (`source`: ``"matches"`` or ``"cnn"``; None for the CNN method), its `confidence`,
/// the `intrinsics` used, its `degeneracy` and the solver's `inliers` — the fields of
/// `relpose infer`'s records.
#[pyclass(name = "PoseEstimate", module = "relpose", frozen, extends = PyRelativePose)]
pub struct PyPoseEstimate {
    record: EstimateRecord,
}

impl PyPoseEstimate {
    /// The estimate of `record` (which has a pose), or None for a failed record.
    pub fn from_record(py: Python<'_>, record: EstimateRecord) -> PyResult<Option<Py<Self>>> {
        let (Some(q), Some(t)) = (record.q, record.t) else { return Ok(None) };
        let pose = RelativePose::from_raw(q, t).map_err(to_pyerr)?;
        let init =
            PyClassInitializer::from(PyRelativePose { inner: pose }).add_subclass(Self { record });
        Py::new(py, init).map(Some)
    }
}

#[pymethods]
impl PyPoseEstimate {
    /// The method, e.g. ``"two-stage:default"``.
    #[getter]
    fn method(&self) -> &str {
        &self.record.method
    }

    /// ``"matches"`` or ``"cnn"`` (features and two-stage); None for the CNN method.
    #[getter]
    fn source(&self) -> Option<&str> {
        self.record.source.as_deref()
    }

    /// The probability that the pose is within 10 degrees (the larger of ROE and RTE; features
    /// and two-stage, docs/FORMATS.md); None for the CNN method.
    #[getter]
    fn confidence(&self) -> Option<f64> {
        self.record.confidence
    }

    /// Which intrinsics were used: ``"pair_list"``, ``"given"``, ``"file"``, ``"exif"``,
    /// ``"shared_focal"`` or ``"none"``; None for the CNN method.
    #[getter]
    fn intrinsics(&self) -> Option<&str> {
        self.record.intrinsics.as_deref()
    }

    /// What the matches leave undetermined in a pose from matches: ``"none"``, ``"planar"``,
    /// ``"pure_rotation"`` (the rotation is determined, the translation direction is not),
    /// ``"focal_unknown"`` or ``"not_checked"``; None for the CNN's pose.
    #[getter]
    fn degeneracy(&self) -> Option<&str> {
        self.record.degeneracy.as_deref()
    }

    /// Inliers of the matches' pose (features and two-stage).
    #[getter]
    fn inliers(&self) -> Option<u64> {
        self.record.inliers
    }

    /// Milliseconds the estimate took.
    #[getter]
    fn time_ms(&self) -> f64 {
        self.record.time_ms
    }

    /// The estimate record as a dict (the fields of docs/FORMATS.md).
    #[getter]
    fn record<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.record)
    }

    fn __repr__(slf: PyRef<'_, Self>) -> String {
        let r = &slf.record;
        // Python's spelling: 'text', a number, or None
        let text =
            |v: &Option<String>| v.as_ref().map_or_else(|| "None".into(), |s| format!("'{s}'"));
        let confidence = r.confidence.map_or_else(|| "None".into(), |c| format!("{c:.3}"));
        format!(
            "PoseEstimate(method='{}', source={}, confidence={confidence}, intrinsics={}, {})",
            r.method,
            text(&r.source),
            text(&r.intrinsics),
            slf.as_super().fields()
        )
    }
}

/// K from a Python argument: a 3x3 matrix or (fx, fy, cx, cy), any numeric sequence or
/// array (checked by the core when it is used).
pub fn k_from_py(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Matrix3<f64>> {
    let np = obj.py().import("numpy")?;
    let bad = || {
        PyTypeError::new_err(format!(
            "{what} must be a 3x3 matrix or (fx, fy, cx, cy), got {}",
            obj.get_type().name().map_or_else(|_| "?".to_owned(), |n| n.to_string())
        ))
    };
    let array = np.call_method1("asarray", (obj, "float64")).map_err(|_| bad())?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    let values: Vec<f64> = array.call_method0("ravel")?.call_method0("tolist")?.extract()?;
    match (shape.as_slice(), values.as_slice()) {
        ([4], &[fx, fy, cx, cy]) => Ok(k_from_params([fx, fy, cx, cy])),
        ([3, 3], v) => Ok(Matrix3::from_row_slice(v)),
        _ => Err(PyValueError::new_err(format!(
            "{what} must be a 3x3 matrix or (fx, fy, cx, cy), got shape {shape:?}"
        ))),
    }
}

/// A pair list argument: a file (JSON or CSV, read by the core; relative image paths against
/// its folder unless `images_dir`) or a list of dicts in the pair-list format (relative to
/// `images_dir` or the working folder).
pub fn pairs_from_py(
    py: Python<'_>,
    pairs: &Bound<'_, PyAny>,
    images_dir: Option<PathBuf>,
) -> PyResult<(Vec<PairRecord>, PathBuf)> {
    if let Ok(path) = pairs.extract::<PathBuf>() {
        let list = py.detach(|| relpose_core::records::read_pairs(&path)).map_err(to_pyerr)?;
        let dir =
            images_dir.unwrap_or_else(|| path.parent().map(PathBuf::from).unwrap_or_default());
        return Ok((list, dir));
    }
    if pairs.cast::<PySequence>().is_err() {
        return Err(PyTypeError::new_err(
            "pairs must be a pair-list file or a list of dicts (JSON values)",
        ));
    }
    let list = records_from_py(pairs, "pairs", PairRecord::check)?;
    if list.is_empty() {
        return Err(Class::Records.err("pairs: the list is empty"));
    }
    Ok((list, images_dir.unwrap_or_default()))
}
