//! Bindings of `relpose_core::metrics`.

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use relpose_core::metrics;

use crate::errors::to_pyerr;

/// ROE in degrees between two quaternions (w, x, y, z); sign-invariant.
#[pyfunction]
fn rotation_error_deg(q_est: [f64; 4], q_gt: [f64; 4]) -> PyResult<f64> {
    metrics::rotation_error_deg(q_est, q_gt).map_err(to_pyerr)
}

/// RTE in degrees between two translation directions.
#[pyfunction]
fn translation_angle_error_deg(t_est: [f64; 3], t_gt: [f64; 3]) -> PyResult<f64> {
    metrics::translation_angle_error_deg(t_est, t_gt).map_err(to_pyerr)
}

fn rows<const N: usize>(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<[f64; N]>> {
    let view = a.as_array();
    if view.ncols() != N {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what} must have {N} columns, got {}",
            view.ncols()
        )));
    }
    Ok(view.rows().into_iter().map(|r| std::array::from_fn(|i| r[i])).collect())
}

/// ROE in degrees for each row of two (N, 4) arrays.
#[pyfunction]
fn rotation_errors_deg<'py>(
    py: Python<'py>,
    q_est: PyReadonlyArray2<'py, f64>,
    q_gt: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (a, b) = (rows::<4>(&q_est, "q_est")?, rows::<4>(&q_gt, "q_gt")?);
    if a.len() != b.len() {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{} estimates but {} ground truths",
            a.len(),
            b.len()
        )));
    }
    let e = a
        .iter()
        .zip(&b)
        .map(|(x, y)| metrics::rotation_error_deg(*x, *y))
        .collect::<Result<Vec<_>, _>>()
        .map_err(to_pyerr)?;
    Ok(PyArray1::from_vec(py, e))
}

/// RTE in degrees for each row of two (N, 3) arrays.
#[pyfunction]
fn translation_angle_errors_deg<'py>(
    py: Python<'py>,
    t_est: PyReadonlyArray2<'py, f64>,
    t_gt: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (a, b) = (rows::<3>(&t_est, "t_est")?, rows::<3>(&t_gt, "t_gt")?);
    if a.len() != b.len() {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{} estimates but {} ground truths",
            a.len(),
            b.len()
        )));
    }
    let e = a
        .iter()
        .zip(&b)
        .map(|(x, y)| metrics::translation_angle_error_deg(*x, *y))
        .collect::<Result<Vec<_>, _>>()
        .map_err(to_pyerr)?;
    Ok(PyArray1::from_vec(py, e))
}

/// Summary of errors in degrees: count, median, mean, p25, p75, p90, max and the shares
/// under 5/10/20/30 degrees (keys ``under_5`` ...), as ``summary.json`` holds it (the core's
/// one serialisation). Failures must already be 180.
#[pyfunction]
fn summary<'py>(
    py: Python<'py>,
    errors: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = metrics::ErrorSummary::from_errors(errors.as_slice()?).map_err(to_pyerr)?;
    crate::records::to_py(py, &s)?
        .cast_into::<PyDict>()
        .map_err(|_| pyo3::exceptions::PyTypeError::new_err("a summary is a dict"))
}

/// Bin edges and cumulative shares.
type Curve<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// The paper's normalised cumulative histogram: (edges, shares) arrays for edges
/// 0, step, ..., max_deg.
#[pyfunction]
#[pyo3(signature = (errors, step_deg = 1.0, max_deg = 180.0))]
fn cumulative_curve<'py>(
    py: Python<'py>,
    errors: PyReadonlyArray1<'py, f64>,
    step_deg: f64,
    max_deg: f64,
) -> PyResult<Curve<'py>> {
    let c = metrics::cumulative_curve(errors.as_slice()?, step_deg, max_deg).map_err(to_pyerr)?;
    Ok((
        PyArray1::from_vec(py, c.iter().map(|p| p.error_deg).collect()),
        PyArray1::from_vec(py, c.iter().map(|p| p.share).collect()),
    ))
}

/// Adds this module's functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rotation_error_deg, m)?)?;
    m.add_function(wrap_pyfunction!(translation_angle_error_deg, m)?)?;
    m.add_function(wrap_pyfunction!(rotation_errors_deg, m)?)?;
    m.add_function(wrap_pyfunction!(translation_angle_errors_deg, m)?)?;
    m.add_function(wrap_pyfunction!(summary, m)?)?;
    m.add_function(wrap_pyfunction!(cumulative_curve, m)?)?;
    m.add("FAILURE_ERROR_DEG", metrics::FAILURE_ERROR_DEG)?;
    Ok(())
}
