//! Bindings of `relpose_core::datasets` and `relpose_core::pairs`.

use std::path::PathBuf;

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use relpose_core::datasets::colmap::{self, Covisibility};
use relpose_core::datasets::{self, DatasetError, Scene, View, dtu};
use relpose_core::frustum::DepthRange;
use relpose_core::nalgebra::Matrix3;
use relpose_core::pairs::{self, PairOptions, PairsError};
use relpose_core::records::PairRecord;

use crate::errors::{to_pyerr, to_pyerr_with_hint};
use crate::records::to_list;

fn mat3<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, m.transpose().as_slice().to_vec()).reshape([3, 3])
}

/// One calibrated view: ``id``, ``image`` (path or None), ``K``, ``R``, ``t`` (world ->
/// camera, ``x_cam = R x_world + t``), ``center``, ``width``, ``height``, ``depth_range``.
#[pyclass(name = "View", module = "relpose.datasets", frozen)]
#[derive(Clone)]
pub struct PyView {
    inner: View,
}

#[pymethods]
impl PyView {
    /// The view's id in its dataset.
    #[getter]
    fn id(&self) -> String {
        self.inner.id.clone()
    }
    /// The image path, or None for a rig without images.
    #[getter]
    fn image(&self) -> Option<PathBuf> {
        self.inner.image.clone()
    }
    /// Intrinsics (3x3) for an image of ``width`` x ``height``.
    #[getter(K)]
    fn k<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        mat3(py, &self.inner.camera.k)
    }
    /// World-to-camera rotation (3x3).
    #[getter(R)]
    fn r<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        mat3(py, &self.inner.camera.pose.rotation_matrix())
    }
    /// World-to-camera translation.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.camera.pose.translation.as_slice())
    }
    /// Camera centre in world coordinates.
    #[getter]
    fn center<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.camera.center().as_slice())
    }
    /// Image width in pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.inner.image_size.width
    }
    /// Image height in pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.inner.image_size.height
    }
    /// (near, far) depths from the dataset, or None.
    #[getter]
    fn depth_range(&self) -> Option<(f64, f64)> {
        self.inner.depth_range.map(|r| (r.near, r.far))
    }
    /// The lens distortion the dataset gives (relpose does not model it; ``K`` is then the
    /// pinhole part) as ``{"model": str, "names": [str], "coefficients": [float]}``, or None
    /// for an undistorted pinhole camera.
    #[getter]
    fn distortion<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(d) = &self.inner.distortion else { return Ok(None) };
        let out = PyDict::new(py);
        out.set_item("model", &d.model)?;
        out.set_item("names", &d.names)?;
        out.set_item("coefficients", &d.coefficients)?;
        Ok(Some(out))
    }
    fn __repr__(&self) -> String {
        format!(
            "View(id={:?}, {}x{}, image={:?})",
            self.inner.id,
            self.inner.image_size.width,
            self.inner.image_size.height,
            self.inner.image
        )
    }
}

/// A scene: a name and calibrated views (``len(scene)``, ``scene[i]``, iteration).
#[pyclass(name = "Scene", module = "relpose.datasets", frozen)]
pub struct PyScene {
    pub inner: Scene,
    /// The co-visibility of the views (COLMAP models with points3D).
    covisibility: Option<Covisibility>,
}

#[pymethods]
impl PyScene {
    /// The scene's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// The views, in dataset order.
    #[getter]
    fn views(&self) -> Vec<PyView> {
        self.inner.views.iter().map(|v| PyView { inner: v.clone() }).collect()
    }
    /// Whether ``pairs(covisibility=True)`` is available (a COLMAP model with points3D).
    #[getter]
    fn has_covisibility(&self) -> bool {
        self.covisibility.is_some()
    }
    fn __len__(&self) -> usize {
        self.inner.views.len()
    }
    fn __getitem__(&self, index: isize) -> PyResult<PyView> {
        let n = self.inner.views.len() as isize;
        let i = if index < 0 { index + n } else { index };
        if !(0..n).contains(&i) {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "view index {index} out of range for {n} views"
            )));
        }
        Ok(PyView { inner: self.inner.views[i as usize].clone() })
    }
    fn __repr__(&self) -> String {
        format!("Scene(name={:?}, views={})", self.inner.name, self.inner.views.len())
    }

    /// The pairs whose truncated frusta overlap by at least ``min_overlap``, as a list of
    /// dicts in the "Pair list" format of docs/FORMATS.md. ``near``/``far`` override the
    /// dataset's depth range. Pairs whose views share their camera centre (no translation
    /// direction) are left out with a ``UserWarning`` that counts them. ``covisibility=True``
    /// (COLMAP models with points3D) takes the overlap from the points' tracks instead: points
    /// both views see over the smaller view's point count.
    #[pyo3(signature = (min_overlap = pairs::DEFAULT_MIN_OVERLAP, near = None, far = None, covisibility = false))]
    fn pairs<'py>(
        &self,
        py: Python<'py>,
        min_overlap: f64,
        near: Option<f64>,
        far: Option<f64>,
        covisibility: bool,
    ) -> PyResult<Bound<'py, PyList>> {
        let mut options = PairOptions::default().with_min_overlap(min_overlap);
        match (near, far) {
            (Some(near), Some(far)) => options = options.with_depth_range(DepthRange { near, far }),
            (None, None) => {}
            _ => {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "give both near and far, or neither",
                ));
            }
        }
        let cov = match (covisibility, &self.covisibility) {
            (false, _) => None,
            (true, Some(c)) => Some(c),
            (true, None) => {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "covisibility=True needs a COLMAP model with a points3D file",
                ));
            }
        };
        if cov.is_some() && (near.is_some() || far.is_some()) {
            return Err(pyo3::exceptions::PyValueError::new_err(
                "near and far set frustum depths; co-visibility pairs use none",
            ));
        }
        let generate = || match cov {
            Some(c) => relpose_core::pairs::covisible(&self.inner, c, min_overlap),
            None => pairs::generate(&self.inner, &options),
        };
        let set = py.detach(generate).map_err(|e| match e {
            PairsError::NoDepthRange { .. } => {
                to_pyerr_with_hint(e, "give one with pairs(near=..., far=...)")
            }
            e => to_pyerr(e),
        })?;
        if let Some(note) = set.no_baseline_note(&self.inner) {
            let warning = py.get_type::<pyo3::exceptions::PyUserWarning>();
            PyErr::warn(py, warning.as_any(), &std::ffi::CString::new(note)?, 1)?;
        }
        let records: Vec<PairRecord> = set.pairs.iter().map(PairRecord::from).collect();
        to_list(py, &records)
    }
}

fn wrap(
    py: Python<'_>,
    f: impl FnOnce() -> Result<Scene, datasets::DatasetError> + Send,
) -> PyResult<PyScene> {
    py.detach(|| f().and_then(datasets::orientation::upright))
        .map(|inner| PyScene { inner, covisibility: None })
        .map_err(|e| match e {
            DatasetError::NoCalibration { .. } => {
                to_pyerr_with_hint(e, "give it with load_dtu(scan, calib=...)")
            }
            e => to_pyerr(e),
        })
}

/// Loads a dataset folder (or Middlebury ``*_par.txt``), detecting its layout.
#[pyfunction]
fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
    match py.detach(|| colmap::read_if_model(&path)).map_err(to_pyerr)? {
        Some(rec) => Ok(PyScene { inner: upright(py, rec.scene)?, covisibility: rec.covisibility }),
        None => wrap(py, || datasets::load_stored(&path)),
    }
}

/// Loads a COLMAP sparse model (``cameras``, ``images``, ``points3D`` as ``.txt`` or ``.bin``;
/// a project folder with ``sparse/0`` too). Views with lens distortion say so in
/// ``View.distortion``; ``Scene.pairs(covisibility=True)`` uses the points' tracks.
#[pyfunction]
fn load_colmap(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
    let rec = py.detach(|| colmap::read(&path)).map_err(to_pyerr)?;
    Ok(PyScene { inner: upright(py, rec.scene)?, covisibility: rec.covisibility })
}

/// The scene in the upright frame of its images (EXIF orientation applied, as every image is
/// decoded).
fn upright(py: Python<'_>, scene: Scene) -> PyResult<Scene> {
    py.detach(|| datasets::orientation::upright(scene)).map_err(to_pyerr)
}

/// Loads a DTU scan folder (``Rectified/scanN``); ``calib`` defaults to two levels up;
/// ``light`` is 0-6 or "max" (default: max if present, else 3, else any other).
#[pyfunction]
#[pyo3(signature = (scan, calib = None, light = None))]
fn load_dtu(
    py: Python<'_>,
    scan: PathBuf,
    calib: Option<PathBuf>,
    light: Option<&str>,
) -> PyResult<PyScene> {
    let light: Option<dtu::Light> =
        light.map(str::parse).transpose().map_err(pyo3::exceptions::PyValueError::new_err)?;
    wrap(py, || dtu::load_scan(&scan, calib.as_deref(), light))
}

/// Loads the DTU rig (cameras without images, 49 or 64 positions) from a ``cal18``
/// folder, or the copy shipped with relpose when ``calib`` is None.
#[pyfunction]
#[pyo3(signature = (calib = None, positions = 49))]
fn load_dtu_rig(py: Python<'_>, calib: Option<PathBuf>, positions: usize) -> PyResult<PyScene> {
    wrap(py, || match &calib {
        Some(dir) => dtu::load_rig(dir, positions),
        None => dtu::bundled_rig(positions),
    })
}

/// Loads an MVSNet folder (``cams/``, ``images/``, ``pair.txt``).
#[pyfunction]
fn load_mvsnet(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
    wrap(py, || datasets::mvsnet::load(&path))
}

/// Loads a Middlebury ``*_par.txt`` file.
#[pyfunction]
fn load_middlebury(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
    wrap(py, || datasets::middlebury::load(&path))
}

/// Loads a Bundler v0.3 / 1DSfM folder (``list.txt`` + ``gt_bundle.out``/``bundle.out``).
#[pyfunction]
fn load_bundler(py: Python<'_>, path: PathBuf) -> PyResult<PyScene> {
    wrap(py, || datasets::bundler::load(&path))
}

/// Adds this module's classes and functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    m.add_class::<PyView>()?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(load_dtu, m)?)?;
    m.add_function(wrap_pyfunction!(load_dtu_rig, m)?)?;
    m.add_function(wrap_pyfunction!(load_mvsnet, m)?)?;
    m.add_function(wrap_pyfunction!(load_middlebury, m)?)?;
    m.add_function(wrap_pyfunction!(load_bundler, m)?)?;
    m.add_function(wrap_pyfunction!(load_colmap, m)?)?;
    m.add("DEFAULT_MIN_OVERLAP", pairs::DEFAULT_MIN_OVERLAP)?;
    Ok(())
}
