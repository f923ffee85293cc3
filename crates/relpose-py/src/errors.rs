//! Maps core errors to the Python exception hierarchy of `relpose.errors`.
//!
//! The classes are defined in Python (`python/relpose/errors.py`) so that each can also be
//! the matching builtin (`DatasetError` is a `ValueError`, a missing file a
//! `FileNotFoundError`); this module picks the class and keeps the core's one-sentence
//! message.

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use relpose_core::Error;
use relpose_core::datasets::DatasetError;

/// The `relpose.errors` class name for a core error.
fn class_name(e: &Error) -> &'static str {
    match e {
        Error::Dataset(DatasetError::Io { source, .. })
            if source.kind() == std::io::ErrorKind::NotFound =>
        {
            "DatasetNotFoundError"
        }
        Error::Dataset(DatasetError::Missing { .. }) => "DatasetNotFoundError",
        Error::Dataset(_) => "DatasetError",
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            "RelposeFileNotFoundError"
        }
        Error::Geometry(_) | Error::Camera(_) | Error::Solve(_) => "GeometryError",
        Error::Metrics(_) => "MetricsError",
        Error::Pairs(_) => "PairsError",
        Error::Preprocess(_) => "ImageError",
        _ => "RelposeError",
    }
}

/// Converts a core error into the matching `relpose.errors` exception.
pub fn to_pyerr(e: impl Into<Error>) -> PyErr {
    let e = e.into();
    let message = e.to_string();
    raise(class_name(&e), message)
}

/// Builds an exception of class `name` from `relpose.errors` with a message.
pub fn raise(name: &str, message: String) -> PyErr {
    Python::attach(|py| {
        let made = py
            .import("relpose.errors")
            .and_then(|m| m.getattr(name))
            .and_then(|cls| cls.call1((message.clone(),)));
        match made {
            Ok(exc) => PyErr::from_value(exc),
            Err(_) => PyRuntimeError::new_err(message),
        }
    })
}
