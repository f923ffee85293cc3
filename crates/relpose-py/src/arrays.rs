//! Array arguments whose wrong dimensionality is one clear sentence: numpy's own extraction
//! says "dimensionality mismatch: from=1, to=2"; these say which shape was expected and given
//! (pyo3 adds the argument's name).

use std::ops::Deref;

use numpy::ndarray::Dimension;
use numpy::{AllowTypeChange, Ix1, Ix2, PyArrayLike};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

/// A float64 array argument of `D` dimensions (anything numpy converts: lists, other dtypes).
pub struct FloatArray<'py, D: Dimension>(PyArrayLike<'py, f64, D, AllowTypeChange>);

/// A 1-D float64 array argument.
pub type FloatArray1<'py> = FloatArray<'py, Ix1>;
/// A 2-D float64 array argument.
pub type FloatArray2<'py> = FloatArray<'py, Ix2>;

impl<'py, D: Dimension> Deref for FloatArray<'py, D> {
    type Target = PyArrayLike<'py, f64, D, AllowTypeChange>;

    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl<'a, 'py, D: Dimension + 'py> FromPyObject<'a, 'py> for FloatArray<'py, D> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let error = match obj.extract::<PyArrayLike<'py, f64, D, AllowTypeChange>>() {
            Ok(array) => return Ok(Self(array)),
            Err(e) => e,
        };
        let want = D::NDIM.unwrap_or(0);
        let shape = obj
            .py()
            .import("numpy")
            .and_then(|np| np.call_method1("shape", (obj,)))
            .and_then(|s| Ok((s.len()?, s.repr()?.to_string())));
        match shape {
            Ok((ndim, shape)) if ndim != want => Err(PyTypeError::new_err(format!(
                "expected a {want}-D array of numbers{}, got one of shape {shape}",
                if want == 2 { " (rows of values)" } else { "" }
            ))),
            _ => Err(error),
        }
    }
}
