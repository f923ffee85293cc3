//! Bindings of `relpose_core::pose`: the `RelativePose` class.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use relpose_core::RelativePose;
use relpose_core::nalgebra::{Matrix3, Vector3};

use crate::errors::to_pyerr;

/// A relative pose from camera 1 to camera 2: ``x_2 = R x_1 + t`` with ``|t| = 1``.
///
/// Built from a raw quaternion (w, x, y, z) and translation, which are normalised (w >= 0,
/// unit t); raises ``GeometryError`` for zero or non-finite input.
#[pyclass(name = "RelativePose", module = "relpose", frozen, subclass)]
#[derive(Clone)]
pub struct PyRelativePose {
    pub inner: RelativePose,
}

pub(crate) fn matrix_to_py<'py>(
    py: Python<'py>,
    m: &Matrix3<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows: Vec<f64> = m.transpose().as_slice().to_vec();
    PyArray1::from_vec(py, rows).reshape([3, 3])
}

fn matrix_from_rows(rows: Vec<Vec<f64>>) -> PyResult<Matrix3<f64>> {
    if rows.len() != 3 || rows.iter().any(|r| r.len() != 3) {
        return Err(pyo3::exceptions::PyValueError::new_err("R must be a 3x3 matrix"));
    }
    Ok(Matrix3::from_fn(|i, j| rows[i][j]))
}

impl PyRelativePose {
    /// `q=[...], t=[...], rotation_deg=...` for the reprs.
    pub(crate) fn fields(&self) -> String {
        let (q, t) = (self.inner.q_wxyz(), self.inner.t());
        format!(
            "q=[{:.6}, {:.6}, {:.6}, {:.6}], t=[{:.6}, {:.6}, {:.6}], rotation_deg={:.3}",
            q[0],
            q[1],
            q[2],
            q[3],
            t[0],
            t[1],
            t[2],
            self.inner.rotation_angle_deg()
        )
    }
}

#[pymethods]
impl PyRelativePose {
    #[new]
    fn new(q: [f64; 4], t: [f64; 3]) -> PyResult<Self> {
        RelativePose::from_raw(q, t).map(|inner| Self { inner }).map_err(to_pyerr)
    }

    /// A relative pose from a 3x3 rotation matrix (checked) and a translation (normalised).
    #[staticmethod]
    fn from_rt(r: Vec<Vec<f64>>, t: [f64; 3]) -> PyResult<Self> {
        let m = matrix_from_rows(r)?;
        RelativePose::from_rt(&m, &Vector3::from(t)).map(|inner| Self { inner }).map_err(to_pyerr)
    }

    /// The relative pose between two world-to-camera poses given as (R1, t1), (R2, t2).
    #[staticmethod]
    fn between(r1: Vec<Vec<f64>>, t1: [f64; 3], r2: Vec<Vec<f64>>, t2: [f64; 3]) -> PyResult<Self> {
        let p1 = relpose_core::Pose::from_rt(&matrix_from_rows(r1)?, &Vector3::from(t1))
            .map_err(to_pyerr)?;
        let p2 = relpose_core::Pose::from_rt(&matrix_from_rows(r2)?, &Vector3::from(t2))
            .map_err(to_pyerr)?;
        RelativePose::between(&p1, &p2).map(|inner| Self { inner }).map_err(to_pyerr)
    }

    /// The unit quaternion (w, x, y, z), w >= 0, as a numpy array.
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.q_wxyz())
    }

    /// The unit translation direction as a numpy array.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.t())
    }

    /// The 3x3 rotation matrix.
    #[getter(R)]
    fn rotation_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_to_py(py, &self.inner.rotation_matrix())
    }

    /// The rotation angle in degrees.
    #[getter]
    fn rotation_deg(&self) -> f64 {
        self.inner.rotation_angle_deg()
    }

    /// The 4x4 matrix [R | t; 0 0 0 1] (unit t).
    fn as_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.inner.matrix4();
        PyArray1::from_vec(py, m.transpose().as_slice().to_vec()).reshape([4, 4])
    }

    /// The pose from camera 2 to camera 1.
    fn inverse(&self) -> Self {
        Self { inner: self.inner.inverse() }
    }

    /// ``self ∘ other``: first ``other`` (1 -> 2), then ``self`` (2 -> 3); both unit
    /// translations are taken as equal in length and the result is normalised.
    fn compose(&self, other: &PyRelativePose) -> PyResult<Self> {
        self.inner.compose(&other.inner).map(|inner| Self { inner }).map_err(to_pyerr)
    }

    fn __repr__(&self) -> String {
        format!("RelativePose({})", self.fields())
    }

    fn __eq__(&self, other: &PyRelativePose) -> bool {
        self.inner == other.inner
    }
}

/// Adds this module's classes to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRelativePose>()
}
