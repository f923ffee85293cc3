//! What `Estimator(method=...)` adds to the CNN: the `PoseEstimate` result (a `RelativePose`
//! with its estimate record: source, confidence, intrinsics), K arguments, and the pair-list
//! run of `Estimator.estimate_pairs`. The work is the core's (`pipeline::images`,
//! `pipeline::two_stage`, `pipeline::intrinsics`).

use std::path::PathBuf;

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PySequence;
use relpose_core::draw::DrawOptions;
use relpose_core::model::ModelError;
use relpose_core::nalgebra::Matrix3;
use relpose_core::pipeline::Estimate;
use relpose_core::pipeline::intrinsics::k_from_params;
use relpose_core::records::{EstimateRecord, PairRecord};
use relpose_core::source::ImageSource as _;

use crate::errors::{Class, to_pyerr};
use crate::model::{Input, extract_input_in};
use crate::pose::{PyRelativePose, matrix_to_py};
use crate::records::{records_from_py, to_py};

/// A `RelativePose` with its estimate record: which method made it, where the pose came
/// from (`source`: ``"matches"`` or ``"cnn"``; None for the CNN method), its `confidence`,
/// the `intrinsics` used, its `degeneracy` and the solver's `inliers` — the fields of
/// `relpose infer`'s records — and, for a pose from matches of `Estimator.estimate`, the
/// matches it was solved on (`matches`, `inlier_mask`, `match_scores`, `K_a`, `K_b`).
#[pyclass(name = "PoseEstimate", module = "relpose", frozen, extends = PyRelativePose)]
pub struct PyPoseEstimate {
    estimate: Estimate,
    /// The image files it was estimated from (for `draw`), when both were files.
    files: Option<[PathBuf; 2]>,
}

impl PyPoseEstimate {
    /// The estimate of `record` (which has a pose), or None for a failed record.
    pub fn from_record(py: Python<'_>, record: EstimateRecord) -> PyResult<Option<Py<Self>>> {
        Self::from_estimate(py, Estimate::from_record(record), None)
    }

    /// The estimate of `estimate` (made from `files`, when both images were files), or None
    /// for a failed record.
    pub fn from_estimate(
        py: Python<'_>,
        estimate: Estimate,
        files: Option<[PathBuf; 2]>,
    ) -> PyResult<Option<Py<Self>>> {
        let Some(pose) = estimate.pose else { return Ok(None) };
        let this = Self { estimate, files };
        let init = PyClassInitializer::from(PyRelativePose { inner: pose }).add_subclass(this);
        Py::new(py, init).map(Some)
    }
}

fn k_to_py<'py>(
    py: Python<'py>,
    k: Option<[f64; 9]>,
) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    k.map(|k| matrix_to_py(py, &Matrix3::from_row_slice(&k))).transpose()
}

#[pymethods]
impl PyPoseEstimate {
    /// The method, e.g. ``"two-stage:default"``.
    #[getter]
    fn method(&self) -> &str {
        &self.estimate.record.method
    }

    /// ``"matches"`` or ``"cnn"`` (features and two-stage); None for the CNN method.
    #[getter]
    fn source(&self) -> Option<&str> {
        self.estimate.record.source.as_deref()
    }

    /// The probability that the pose is within 10 degrees (the larger of ROE and RTE,
    /// docs/FORMATS.md); None for a record that has none.
    #[getter]
    fn confidence(&self) -> Option<f64> {
        self.estimate.record.confidence
    }

    /// Which intrinsics were used: ``"pair_list"``, ``"given"``, ``"file"``, ``"exif"``,
    /// ``"shared_focal"`` or ``"none"``; None for the CNN method.
    #[getter]
    fn intrinsics(&self) -> Option<&str> {
        self.estimate.record.intrinsics.as_deref()
    }

    /// What the matches leave undetermined in a pose from matches: ``"none"``, ``"planar"``,
    /// ``"pure_rotation"`` (the rotation is determined, the translation direction is not),
    /// ``"focal_unknown"`` or ``"not_checked"``; None for the CNN's pose.
    #[getter]
    fn degeneracy(&self) -> Option<&str> {
        self.estimate.record.degeneracy.as_deref()
    }

    /// Inliers of the matches' pose (features and two-stage).
    #[getter]
    fn inliers(&self) -> Option<u64> {
        self.estimate.record.inliers
    }

    /// Milliseconds the estimate took.
    #[getter]
    fn time_ms(&self) -> f64 {
        self.estimate.record.time_ms
    }

    /// The estimate record as a dict (the fields of docs/FORMATS.md).
    #[getter]
    fn record<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.estimate.record)
    }

    /// The matches the pose was solved on, an (N, 4) array of pixels: x, y in image a, then
    /// x, y in image b (the images as decoded); None for the CNN's pose and for estimates of
    /// batches and pair lists.
    #[getter]
    fn matches<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        let Some(c) = &self.estimate.correspondences else { return Ok(None) };
        let flat: Vec<f64> = c.points.iter().flatten().copied().collect();
        PyArray1::from_vec(py, flat).reshape([c.len(), 4]).map(Some)
    }

    /// Which of `matches` the pose explains, an (N,) bool array; None where `matches` is.
    #[getter]
    fn inlier_mask<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<bool>>> {
        self.estimate.correspondences.as_ref().map(|c| PyArray1::from_slice(py, &c.inliers))
    }

    /// Each match's score, an (N,) float32 array: LighterGlue's probability, or the
    /// descriptors' cosine similarity with ``matcher="mnn"``; None where `matches` is.
    #[getter]
    fn match_scores<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f32>>> {
        self.estimate.correspondences.as_ref().map(|c| PyArray1::from_slice(py, &c.scores))
    }

    /// The 3x3 K the pose from matches was solved with for image a (given, read, or the
    /// focal length the solver settled on without intrinsics); None for the CNN's pose.
    #[getter(K_a)]
    fn k_a<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        k_to_py(py, self.estimate.record.k_a)
    }

    /// The same for image b.
    #[getter(K_b)]
    fn k_b<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        k_to_py(py, self.estimate.record.k_b)
    }

    /// Draws the two images side by side with the inlier matches (coloured by score, red to
    /// green), a few epipolar lines and the pose into the PNG file `path` (what
    /// ``relpose infer a b --draw path`` writes). `a` and `b` are the images the estimate was
    /// made from: needed for arrays, taken from the estimate's files otherwise.
    #[pyo3(signature = (path, a=None, b=None, channels="rgb", height=600))]
    fn draw(
        &self,
        py: Python<'_>,
        path: PathBuf,
        a: Option<&Bound<'_, PyAny>>,
        b: Option<&Bound<'_, PyAny>>,
        channels: &str,
        height: u32,
    ) -> PyResult<()> {
        let inputs = match (a, b, &self.files) {
            (Some(a), Some(b), _) => {
                [extract_input_in(a, channels)?, extract_input_in(b, channels)?]
            }
            (None, None, Some([a, b])) => [Input::Path(a.clone()), Input::Path(b.clone())],
            (None, None, None) => {
                return Err(PyValueError::new_err(
                    "this estimate was not made from two image files: give the images, \
                     draw(path, a, b)",
                ));
            }
            _ => return Err(PyValueError::new_err("give both images (a and b) or neither")),
        };
        let estimate = &self.estimate;
        let options = DrawOptions { height, ..DrawOptions::default() };
        py.detach(|| -> Result<(), Box<relpose_core::Error>> {
            let load = |i: &Input| {
                i.load().map_err(|source| {
                    Box::new(ModelError::Image { label: i.label(), source }.into())
                })
            };
            let (a, b) = (load(&inputs[0])?, load(&inputs[1])?);
            relpose_core::draw::write_png(&path, &a, &b, estimate, &options)
                .map_err(|e| Box::new(e.into()))
        })
        .map_err(|e| to_pyerr(*e))
    }

    fn __repr__(slf: PyRef<'_, Self>) -> String {
        let r = &slf.estimate.record;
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
