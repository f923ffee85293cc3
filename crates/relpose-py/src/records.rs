//! Bindings of `relpose_core::records` (pair lists and estimate records, JSON or CSV by file
//! extension) and of the intrinsics resize of `relpose_core::camera`.

use std::path::PathBuf;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyList;
use relpose_core::ImageSize;
use relpose_core::nalgebra::Matrix3;
use relpose_core::records::{self, EstimateRecord};

use crate::datasets::json_to_py;
use crate::errors::{Class, to_pyerr};

pub(crate) fn to_list<'py, T: serde::Serialize>(
    py: Python<'py>,
    items: &[T],
) -> PyResult<Bound<'py, PyList>> {
    let value = serde_json::to_value(items).map_err(|e| Class::Records.err(e.to_string()))?;
    json_to_py(py, &value)?
        .cast_into::<PyList>()
        .map_err(|_| Class::Records.err("records are not a list"))
}

/// Reads a pair list (JSON array, or CSV / Parquet by the ``.csv`` / ``.parquet`` extension) as a list of dicts. With
/// ``images_dir``, relative image paths are resolved against it as ``relpose infer --images``
/// does (the core's ``estimate::resolve_image``).
#[pyfunction]
#[pyo3(signature = (path, images_dir=None))]
fn read_pairs<'py>(
    py: Python<'py>,
    path: PathBuf,
    images_dir: Option<PathBuf>,
) -> PyResult<Bound<'py, PyList>> {
    let mut pairs = py.detach(|| records::read_pairs(&path)).map_err(to_pyerr)?;
    if let Some(dir) = images_dir {
        for pair in &mut pairs {
            for image in [&mut pair.image_a, &mut pair.image_b].into_iter().flatten() {
                *image = relpose_core::estimate::resolve_image(&dir, image)
                    .to_string_lossy()
                    .into_owned();
            }
        }
    }
    to_list(py, &pairs)
}

/// Reads estimate records (JSON array, or CSV / Parquet by the ``.csv`` / ``.parquet`` extension) as a list of dicts.
#[pyfunction]
fn read_estimates<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyList>> {
    let estimates = py.detach(|| records::read_estimates(&path)).map_err(to_pyerr)?;
    to_list(py, &estimates)
}

/// Writes estimate records (dicts with the fields of docs/FORMATS.md) as JSON, or CSV / Parquet by
/// the ``.csv`` / ``.parquet`` extension; parent folders are created.
#[pyfunction]
fn write_estimates(py: Python<'_>, path: PathBuf, records: &Bound<'_, PyAny>) -> PyResult<()> {
    let text: String = py.import("json")?.call_method1("dumps", (records,))?.extract()?;
    let parsed: Vec<EstimateRecord> = serde_json::from_str(&text)
        .map_err(|e| Class::Records.err(format!("estimate records: {e}")))?;
    py.detach(|| records::write_estimates(&path, &parsed)).map_err(to_pyerr)
}

/// Writes a pair list (dicts with the fields of docs/FORMATS.md, any of them null) as JSON, or
/// CSV / Parquet by the ``.csv`` / ``.parquet`` extension; parent folders are created.
#[pyfunction]
fn write_pairs(py: Python<'_>, path: PathBuf, pairs: &Bound<'_, PyAny>) -> PyResult<()> {
    let text: String = py.import("json")?.call_method1("dumps", (pairs,))?.extract()?;
    let parsed: Vec<records::PairRecord> =
        serde_json::from_str(&text).map_err(|e| Class::Records.err(format!("pair list: {e}")))?;
    let format = records::Format::from_path(&path);
    py.detach(|| records::write_pair_records(Some(&path), &parsed, format)).map_err(to_pyerr)
}

/// K (3x3) for an image squashed from ``size_from`` to ``size_to`` (each (width, height)):
/// ``u' = s (u + 0.5) - 0.5`` per axis, as the core resizes images.
#[pyfunction]
fn resized_intrinsics<'py>(
    py: Python<'py>,
    k: PyReadonlyArray2<'py, f64>,
    size_from: (u32, u32),
    size_to: (u32, u32),
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v = k.as_array();
    if v.shape() != [3, 3] {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "K must be 3x3, got {:?}",
            v.shape()
        )));
    }
    if size_from.0 == 0 || size_from.1 == 0 || size_to.0 == 0 || size_to.1 == 0 {
        return Err(pyo3::exceptions::PyValueError::new_err("image sizes must be positive"));
    }
    let m = Matrix3::from_fn(|i, j| v[[i, j]]);
    let r = relpose_core::camera::resized_intrinsics(
        &m,
        ImageSize::new(size_from.0, size_from.1),
        ImageSize::new(size_to.0, size_to.1),
    );
    PyArray1::from_vec(py, r.transpose().as_slice().to_vec()).reshape([3, 3])
}

/// Adds this module's functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(read_estimates, m)?)?;
    m.add_function(wrap_pyfunction!(write_estimates, m)?)?;
    m.add_function(wrap_pyfunction!(write_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(resized_intrinsics, m)?)?;
    Ok(())
}
