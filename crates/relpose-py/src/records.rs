//! Bindings of `relpose_core::records` (pair lists and estimate records, JSON or CSV by file
//! extension) and of the intrinsics resize of `relpose_core::camera`.

use std::path::PathBuf;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use relpose_core::ImageSize;
use relpose_core::RelativePose;
use relpose_core::evaluate::{self, MethodErrors, MethodSummary};
use relpose_core::nalgebra::Matrix3;
use relpose_core::records::{self, EstimateRecord, PairRecord};
use serde::de::DeserializeOwned;

use crate::errors::{Class, to_pyerr};

/// A core value (a record, a summary, a list of them) as Python objects: structs as dicts,
/// vectors as lists, numbers, str and None, as its JSON reads (`pythonize`).
pub(crate) fn to_py<'py, T: serde::Serialize + ?Sized>(
    py: Python<'py>,
    value: &T,
) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, value).map_err(|e| Class::Records.err(e.to_string()))
}

/// [`to_py`] of records, as a list.
pub(crate) fn to_list<'py, T: serde::Serialize>(
    py: Python<'py>,
    items: &[T],
) -> PyResult<Bound<'py, PyList>> {
    to_py(py, items)?
        .cast_into::<PyList>()
        .map_err(|_| Class::Records.err("records are not a list"))
}

/// A core value from Python objects with its fields (dicts or other mappings, lists or
/// tuples, numbers, str, None: `depythonize`). A value that does not fit is a `RecordsError`
/// that names it from `what` on: `pairs[2].q[1]: ...`.
pub(crate) fn from_py<T: DeserializeOwned>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<T> {
    let mut de = pythonize::Depythonizer::from_object(obj);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let at = match e.path().to_string() {
            root if root == "." => String::new(),
            index if index.starts_with('[') => index,
            field => format!(".{field}"),
        };
        let message = format!("{what}{at}: {}", e.inner());
        match PyErr::from(e.into_inner()) {
            // An interrupt (or exit) while reading is not a malformed record.
            err if !err.is_instance_of::<pyo3::exceptions::PyException>(obj.py()) => err,
            _ => Class::Records.err(message),
        }
    })
}

/// Records from Python objects ([`from_py`]), each checked as the core checks the records it
/// reads (`check`: `PairRecord::check`, `EstimateRecord::check`): `what[i]: ...` names a bad one.
pub(crate) fn records_from_py<T: DeserializeOwned>(
    obj: &Bound<'_, PyAny>,
    what: &str,
    check: impl Fn(&T) -> Result<(), String>,
) -> PyResult<Vec<T>> {
    let list: Vec<T> = from_py(obj, what)?;
    for (i, item) in list.iter().enumerate() {
        check(item).map_err(|m| Class::Records.err(format!("{what}[{i}]: {m}")))?;
    }
    Ok(list)
}

/// Reads a pair list (JSON array, or CSV / Parquet / an hloc ``pairs.txt`` by the ``.csv`` /
/// ``.parquet`` / ``.txt`` extension) as a list of dicts. With
/// ``images_dir``, relative image paths are resolved against it as ``relpose infer --images``
/// does (the core's ``pipeline::resolve_image``).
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
                *image = relpose_core::pipeline::resolve_image(&dir, image)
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
    // The core checks every record it writes, naming the file and entry.
    let parsed: Vec<EstimateRecord> = from_py(records, "records")?;
    py.detach(|| records::write_estimates(&path, &parsed)).map_err(to_pyerr)
}

/// The estimate record (docs/FORMATS.md "Estimates") of ``method`` on ``pair`` (a pair-list
/// dict): the estimate ``q`` (w, x, y, z) and ``t`` (a valid pose, kept as given; both None
/// for a failure), errors against the pair's ground truth when it has one (failures as 180
/// degrees). The core's builder (``EstimateRecord::from_q_t``), the one of ``relpose eval``.
#[pyfunction]
#[pyo3(signature = (method, pair, q=None, t=None, time_ms=0.0, inliers=None))]
fn estimate_record<'py>(
    py: Python<'py>,
    method: &str,
    pair: &Bound<'py, PyAny>,
    q: Option<[f64; 4]>,
    t: Option<[f64; 3]>,
    time_ms: f64,
    inliers: Option<u64>,
) -> PyResult<Bound<'py, PyAny>> {
    let pair: PairRecord = from_py(pair, "pair")?;
    pair.check().map_err(|m| Class::Records.err(format!("pair: {m}")))?;
    let estimate = match (q, t) {
        (Some(q), Some(t)) => {
            RelativePose::from_raw(q, t).map_err(to_pyerr)?;
            Some((q, t))
        }
        _ => None,
    };
    let mut record = EstimateRecord::from_q_t(method, &pair, estimate, time_ms);
    record.inliers = inliers;
    to_py(py, &record)
}

/// The summary (docs/FORMATS.md "Summary") of one method's estimate records: pairs,
/// failures, ROE and RTE summaries (failures as 180 degrees), time per pair. ``method``
/// defaults to the records' own; ``set`` names the evaluation set.
#[pyfunction]
#[pyo3(signature = (records, method=None, set=None))]
fn summarise<'py>(
    py: Python<'py>,
    records: &Bound<'py, PyAny>,
    method: Option<String>,
    set: Option<String>,
) -> PyResult<Bound<'py, PyAny>> {
    let parsed = records_from_py(records, "records", EstimateRecord::check)?;
    let method = method
        .or_else(|| parsed.first().map(|r| r.method.clone()))
        .ok_or_else(|| Class::Records.err("no records to summarise"))?;
    let summary =
        MethodSummary::from_records(&method, set.as_deref(), &parsed).map_err(to_pyerr)?;
    to_py(py, &summary)
}

/// Writes summaries (dicts of :func:`summarise`) as ``summary.json``, atomically; the text
/// ``relpose eval`` writes.
#[pyfunction]
fn write_summaries(py: Python<'_>, path: PathBuf, summaries: &Bound<'_, PyAny>) -> PyResult<()> {
    let parsed: Vec<MethodSummary> = from_py(summaries, "summaries")?;
    py.detach(|| evaluate::write_summaries(&path, &parsed)).map_err(to_pyerr)
}

/// Draws the cumulative ROE and RTE curves of ``methods`` (``{method: records}``, in order)
/// with the core's plotter, as ``relpose eval`` does: ``<stems[0]>.svg/.png`` and
/// ``<stems[1]>.svg/.png`` in ``out_dir``, each written atomically. Returns the files.
#[pyfunction]
#[pyo3(signature = (out_dir, methods, max_deg=180.0, stems=("roe".to_owned(), "rte".to_owned()), title=None))]
fn write_curves(
    py: Python<'_>,
    out_dir: PathBuf,
    methods: &Bound<'_, PyDict>,
    max_deg: f64,
    stems: (String, String),
    title: Option<String>,
) -> PyResult<Vec<PathBuf>> {
    let mut errors = Vec::with_capacity(methods.len());
    for (name, records) in methods.iter() {
        let name: String = name.extract()?;
        let parsed =
            records_from_py(&records, &format!("records of {name}"), EstimateRecord::check)?;
        errors.push(MethodErrors::from_records(&name, &parsed));
    }
    py.detach(|| {
        evaluate::write_curves(&out_dir, [&stems.0, &stems.1], &errors, max_deg, title.as_deref())
    })
    .map_err(to_pyerr)
}

/// Writes a pair list (dicts with the fields of docs/FORMATS.md, any of them null) as JSON, or
/// CSV / Parquet by the ``.csv`` / ``.parquet`` extension, or an hloc ``pairs.txt`` (``.txt``:
/// ``image_a image_b`` a line, the paths as given); parent folders are created.
#[pyfunction]
fn write_pairs(py: Python<'_>, path: PathBuf, pairs: &Bound<'_, PyAny>) -> PyResult<()> {
    let parsed = records_from_py(pairs, "pairs", PairRecord::check)?;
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
    m.add_function(wrap_pyfunction!(estimate_record, m)?)?;
    m.add_function(wrap_pyfunction!(summarise, m)?)?;
    m.add_function(wrap_pyfunction!(write_summaries, m)?)?;
    m.add_function(wrap_pyfunction!(write_curves, m)?)?;
    m.add_function(wrap_pyfunction!(write_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(resized_intrinsics, m)?)?;
    Ok(())
}
