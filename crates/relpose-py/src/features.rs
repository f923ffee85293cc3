//! Bindings of `relpose_core::features`: the `XFeat` class (the embedded network and the
//! sparse extraction), its `Features` results and `match_descriptors`.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use relpose_core::features::{
    self, DIM, FeatureError, MatchOptions, XFeat as CoreXFeat, XFeatOptions,
};
use relpose_core::model::{ModelError, ModelOptions};
use relpose_core::source::ImageSource;

use crate::errors::to_pyerr;
use crate::model::{extract_input_in, this_pythons_onnxruntime};

fn features_err(e: FeatureError) -> PyErr {
    match e {
        // An argument of ours out of range: a plain ValueError, as for the other options.
        FeatureError::InvalidOption { .. } => PyValueError::new_err(e.to_string()),
        other => to_pyerr(other),
    }
}

/// Keypoints (N, 2) float32 pixels (x, y), scores (N,), unit descriptors (N, 64) of one
/// image, best score first.
#[pyclass(frozen, module = "relpose._relpose")]
pub struct Features {
    inner: features::Features,
}

#[pymethods]
impl Features {
    /// Keypoints (N, 2), x then y, in the input image's pixels.
    #[getter]
    fn keypoints<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let n = self.inner.len();
        let flat: Vec<f32> = self.inner.keypoints.iter().flatten().copied().collect();
        Array2::from_shape_vec((n, 2), flat).unwrap_or_default().into_pyarray(py)
    }

    /// Scores (N,).
    #[getter]
    fn scores<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.inner.scores.clone().into_pyarray(py)
    }

    /// Descriptors (N, 64), unit length.
    #[getter]
    fn descriptors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let n = self.inner.len();
        Array2::from_shape_vec((n, DIM), self.inner.descriptors.clone())
            .unwrap_or_default()
            .into_pyarray(py)
    }

    /// The input image's (width, height).
    #[getter]
    fn image_size(&self) -> (u32, u32) {
        (self.inner.image_size.width, self.inner.image_size.height)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        let s = self.inner.image_size;
        format!("Features({} keypoints, image {}x{})", self.inner.len(), s.width, s.height)
    }
}

/// XFeat keypoints and descriptors (the network embedded in relpose, on ONNX Runtime).
/// `max_side` downsizes images whose longer side exceeds it (None: the stored size).
#[pyclass(frozen, name = "XFeat", module = "relpose._relpose")]
pub struct PyXFeat {
    inner: CoreXFeat,
}

#[pymethods]
impl PyXFeat {
    #[new]
    #[pyo3(signature = (top_k = 4096, detection_threshold = 0.05, max_side = None, threads = None))]
    fn new(
        py: Python<'_>,
        top_k: usize,
        detection_threshold: f32,
        max_side: Option<u32>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let mut model = ModelOptions::default();
        if let Some(t) = threads {
            model = model.with_threads(t);
        }
        if let Some(host) = this_pythons_onnxruntime(py) {
            model = model.with_host_runtime_library(host);
        }
        let options = XFeatOptions { top_k, detection_threshold, max_side };
        let inner = py.detach(|| CoreXFeat::embedded(&model, options)).map_err(features_err)?;
        Ok(Self { inner })
    }

    /// Keypoints and descriptors of an image (a path, an array or a PIL image); `channels`
    /// ``"bgr"`` for an array in OpenCV's order.
    #[pyo3(signature = (image, channels = "rgb"))]
    fn detect(
        &self,
        py: Python<'_>,
        image: &Bound<'_, PyAny>,
        channels: &str,
    ) -> PyResult<Features> {
        let input = extract_input_in(image, channels)?;
        let result = py.detach(|| {
            let rgb = input
                .load()
                .map_err(|source| ModelError::Image { label: input.label(), source })?;
            self.inner.detect(&rgb)
        });
        result.map(|inner| Features { inner }).map_err(features_err)
    }

    fn __repr__(&self) -> String {
        let o = self.inner.options();
        format!(
            "XFeat(top_k={}, detection_threshold={}, max_side={:?})",
            o.top_k, o.detection_threshold, o.max_side
        )
    }
}

fn descriptors(a: &PyReadonlyArray2<'_, f32>, what: &str) -> PyResult<Vec<f32>> {
    let shape = a.as_array().dim();
    if shape.1 != DIM {
        return Err(PyValueError::new_err(format!(
            "{what} must have shape (N, {DIM}), got ({}, {})",
            shape.0, shape.1
        )));
    }
    Ok(a.as_array().iter().copied().collect())
}

/// Index pairs (M, 2) and similarities (M,) of matches.
type MatchArrays<'py> = (Bound<'py, PyArray2<i64>>, Bound<'py, PyArray1<f32>>);

/// Mutual nearest neighbours of two descriptor sets by cosine similarity (XFeat's `match`),
/// optionally above `min_cossim` and passing Lowe's `ratio` test. Returns the index pairs
/// (M, 2) int64 and their similarities (M,).
#[pyfunction]
#[pyo3(signature = (a, b, min_cossim = None, ratio = None))]
fn match_descriptors<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f32>,
    b: PyReadonlyArray2<'py, f32>,
    min_cossim: Option<f32>,
    ratio: Option<f32>,
) -> PyResult<MatchArrays<'py>> {
    let (da, db) = (descriptors(&a, "a")?, descriptors(&b, "b")?);
    let opts = MatchOptions { min_cossim, ratio };
    let matches = py.detach(|| features::match_descriptors(&da, &db, &opts, None));
    let idx: Vec<i64> = matches.iter().flat_map(|m| [m.a as i64, m.b as i64]).collect();
    let sims: Vec<f32> = matches.iter().map(|m| m.similarity).collect();
    let idx = Array2::from_shape_vec((matches.len(), 2), idx).unwrap_or_default();
    Ok((idx.into_pyarray(py), sims.into_pyarray(py)))
}

/// Adds this module's classes and functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyXFeat>()?;
    m.add_class::<Features>()?;
    m.add_function(wrap_pyfunction!(match_descriptors, m)?)?;
    Ok(())
}
