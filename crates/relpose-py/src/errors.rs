//! The exception classes of relpose and the one mapping from core errors to them.
//!
//! The classes are created here, once per interpreter, when the extension module is first
//! imported: [`RelposeError`] with `create_exception!`, and each family below as a subclass
//! of its parent relpose class *and* of the matching builtin (`DatasetError` is a
//! `ValueError`, a missing file a `FileNotFoundError`), which pyo3 cannot declare directly,
//! so they are made with Python's `type(name, bases, namespace)`. `relpose.errors`
//! re-exports them. Raising never looks a class up by name: [`to_pyerr`] picks a [`Class`]
//! with one match over the core's error types and keeps the core's one-sentence message.

use std::io::ErrorKind;

use pyo3::exceptions::{PyException, PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};
use relpose_core::Error;
use relpose_core::datasets::DatasetError;
use relpose_core::export::colmap_database::ExportError;
use relpose_core::features::FeatureError;
use relpose_core::model::ModelError;
use relpose_core::pipeline::EstimateError;
use relpose_core::pipeline::intrinsics::IntrinsicsError;
use relpose_core::preprocess::PreprocessError;
use relpose_core::records::RecordsError;
use relpose_core::retrieval::RetrievalError;
use relpose_core::synth::SynthError;

/// The module the classes say they live in: the public one that re-exports them, so that
/// tracebacks read `relpose.errors.DatasetError` and the exceptions pickle.
const MODULE: &str = "relpose.errors";

pyo3::create_exception!(
    relpose.errors,
    RelposeError,
    PyException,
    "Base class of every relpose error."
);

/// A relpose exception class other than the base [`RelposeError`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// A training checkpoint holds something other than plain data (raised by Python code).
    Checkpoint,
    /// A dataset file is malformed.
    Dataset,
    /// A dataset file or folder is missing.
    DatasetNotFound,
    /// A file relpose was asked to read does not exist.
    FileNotFound,
    /// A pose, camera or vector is degenerate or not finite.
    Geometry,
    /// Errors could not be computed or summarised.
    Metrics,
    /// Pairs could not be generated.
    Pairs,
    /// A pair list or estimates file is malformed.
    Records,
    /// An image could not be decoded or has an unsupported shape or dtype.
    Image,
    /// A model could not be loaded or run.
    Model,
    /// A synthetic scene could not be generated.
    Synth,
}

/// The builtin a class also derives from.
#[derive(Clone, Copy)]
enum Builtin {
    Value,
    FileNotFound,
    Runtime,
}

impl Builtin {
    fn type_object(self, py: Python<'_>) -> Bound<'_, PyType> {
        match self {
            Builtin::Value => py.get_type::<PyValueError>(),
            Builtin::FileNotFound => py.get_type::<PyFileNotFoundError>(),
            Builtin::Runtime => py.get_type::<PyRuntimeError>(),
        }
    }
}

/// Where a class sits in the hierarchy: its relpose parent (None: [`RelposeError`]) and the
/// builtin it also derives from.
struct Spec {
    name: &'static str,
    parent: Option<Class>,
    builtin: Builtin,
    doc: &'static str,
}

impl Class {
    /// Every class, in declaration order (parents before children: the order they are built).
    pub const ALL: [Class; 11] = [
        Class::Checkpoint,
        Class::Dataset,
        Class::DatasetNotFound,
        Class::FileNotFound,
        Class::Geometry,
        Class::Metrics,
        Class::Pairs,
        Class::Records,
        Class::Image,
        Class::Model,
        Class::Synth,
    ];

    fn spec(self) -> Spec {
        let (name, parent, builtin, doc) = match self {
            Class::Checkpoint => (
                "CheckpointError",
                None,
                Builtin::Value,
                "A training checkpoint holds something other than plain data and tensors \
                 (refused unread).",
            ),
            Class::Dataset => (
                "DatasetError",
                None,
                Builtin::Value,
                "A dataset file is malformed (the message names the file and line).",
            ),
            Class::DatasetNotFound => (
                "DatasetNotFoundError",
                Some(Class::Dataset),
                Builtin::FileNotFound,
                "A dataset file or folder is missing.",
            ),
            Class::FileNotFound => (
                "RelposeFileNotFoundError",
                None,
                Builtin::FileNotFound,
                "A file relpose was asked to read does not exist.",
            ),
            Class::Geometry => (
                "GeometryError",
                None,
                Builtin::Value,
                "A pose, camera or vector is degenerate or not finite.",
            ),
            Class::Metrics => (
                "MetricsError",
                None,
                Builtin::Value,
                "Errors could not be computed or summarised (empty input, invalid angle).",
            ),
            Class::Pairs => (
                "PairsError",
                None,
                Builtin::Value,
                "Pairs could not be generated (bad threshold, missing depth range).",
            ),
            Class::Records => (
                "RecordsError",
                None,
                Builtin::Value,
                "A pair list or estimates file is malformed (the message names the file and row).",
            ),
            Class::Image => (
                "ImageError",
                None,
                Builtin::Value,
                "An image could not be decoded or has an unsupported shape or dtype.",
            ),
            Class::Model => {
                ("ModelError", None, Builtin::Runtime, "A model could not be loaded or run.")
            }
            Class::Synth => {
                ("SynthError", None, Builtin::Value, "A synthetic scene could not be generated.")
            }
        };
        Spec { name, parent, builtin, doc }
    }

    /// The class object (built on first use, normally at module import).
    pub fn type_object(self, py: Python<'_>) -> PyResult<Bound<'_, PyType>> {
        let classes = CLASSES.get_or_try_init(py, || build(py))?;
        classes
            .get(self as usize)
            .map(|c| c.bind(py).clone())
            .ok_or_else(|| PyRuntimeError::new_err(format!("{} was not built", self.spec().name)))
    }

    /// An exception of this class with `message`.
    pub fn err(self, message: impl Into<String>) -> PyErr {
        let message = message.into();
        Python::attach(|py| match self.type_object(py) {
            Ok(class) => PyErr::from_type(class, message),
            Err(e) => e,
        })
    }
}

/// The classes, in the order of [`Class::ALL`].
static CLASSES: PyOnceLock<Vec<Py<PyType>>> = PyOnceLock::new();

fn build(py: Python<'_>) -> PyResult<Vec<Py<PyType>>> {
    let make_type = py.get_type::<PyType>();
    let mut built: Vec<Py<PyType>> = Vec::with_capacity(Class::ALL.len());
    for (index, class) in Class::ALL.into_iter().enumerate() {
        if class as usize != index {
            return Err(PyRuntimeError::new_err("Class::ALL is not in declaration order"));
        }
        let spec = class.spec();
        let parent = match spec.parent {
            None => py.get_type::<RelposeError>(),
            Some(p) => built.get(p as usize).map(|t| t.bind(py).clone()).ok_or_else(|| {
                PyRuntimeError::new_err(format!("{} is built before its parent", spec.name))
            })?,
        };
        let bases = PyTuple::new(py, [parent, spec.builtin.type_object(py)])?;
        let namespace = PyDict::new(py);
        namespace.set_item("__module__", MODULE)?;
        namespace.set_item("__doc__", spec.doc)?;
        let made = make_type.call1((spec.name, bases, namespace))?.cast_into::<PyType>()?;
        built.push(made.unbind());
    }
    Ok(built)
}

/// The class a core error is raised as: one match over the core's error families.
pub fn class_of(e: &Error) -> Option<Class> {
    match e {
        Error::Dataset(d) => Some(dataset_class(d)),
        Error::Geometry(_) | Error::Camera(_) | Error::Solve(_) => Some(Class::Geometry),
        Error::Metrics(_) => Some(Class::Metrics),
        Error::Pairs(_) => Some(Class::Pairs),
        Error::Model(m) => Some(model_class(m)),
        Error::Features(f) => Some(feature_class(f)),
        Error::Estimate(e) => estimate_class(e),
        Error::Export(ExportError::Estimate(e)) => estimate_class(e),
        Error::Export(ExportError::Image(p)) => Some(preprocess_class(p)),
        Error::Export(ExportError::Database(_)) => None,
        Error::Export(_) => Some(Class::Records),
        Error::Records(r) => Some(records_class(r)),
        Error::Retrieval(r) => Some(retrieval_class(r)),
        Error::Preprocess(p) => Some(preprocess_class(p)),
        Error::Synth(s) => Some(synth_class(s)),
        Error::Io { source, .. } if source.kind() == ErrorKind::NotFound => {
            Some(Class::FileNotFound)
        }
        // No finer class than the base: a failed write, a cancelled run, a plot, a picture.
        Error::Io { .. } | Error::Plot(_) | Error::Draw(_) => None,
        // `Error` is non-exhaustive: a family added to the core is a `RelposeError` until it
        // gets its own arm here.
        _ => None,
    }
}

fn dataset_class(e: &DatasetError) -> Class {
    match e {
        DatasetError::Io { source, .. } if source.kind() == ErrorKind::NotFound => {
            Class::DatasetNotFound
        }
        DatasetError::Missing { .. } | DatasetError::NoCalibration { .. } => Class::DatasetNotFound,
        _ => Class::Dataset,
    }
}

fn model_class(e: &ModelError) -> Class {
    match e {
        ModelError::ModelNotFound { .. }
        | ModelError::MissingFile { .. }
        | ModelError::NotAFolder { .. } => Class::FileNotFound,
        ModelError::Image { source, .. } => preprocess_class(source),
        _ => Class::Model,
    }
}

fn feature_class(e: &FeatureError) -> Class {
    match e {
        FeatureError::Model(m) => model_class(m),
        FeatureError::ImageTooSmall { .. } => Class::Image,
        FeatureError::InvalidOption { .. } => Class::Geometry,
        // `FeatureError` is non-exhaustive: a new variant is a model failure until it gets
        // its own arm here.
        _ => Class::Model,
    }
}

fn preprocess_class(e: &PreprocessError) -> Class {
    match e {
        PreprocessError::Read { source, .. } if source.kind() == ErrorKind::NotFound => {
            Class::FileNotFound
        }
        _ => Class::Image,
    }
}

fn intrinsics_class(e: &IntrinsicsError) -> Option<Class> {
    match e {
        IntrinsicsError::Io { source, .. } if source.kind() == ErrorKind::NotFound => {
            Some(Class::FileNotFound)
        }
        IntrinsicsError::Io { .. } => None,
        IntrinsicsError::File { .. } => Some(Class::Records),
        _ => Some(Class::Geometry),
    }
}

/// The class of an estimation error (`None`: the base class, as for a cancelled run).
fn estimate_class(e: &EstimateError) -> Option<Class> {
    match e {
        EstimateError::Model(m) => Some(model_class(m)),
        EstimateError::Features { source, .. }
        | EstimateError::Network { source, .. }
        | EstimateError::Matching { source } => Some(feature_class(source)),
        EstimateError::MissingModel { .. } => Some(Class::Model),
        EstimateError::Intrinsics(i) => intrinsics_class(i),
        EstimateError::NoImage { .. } | EstimateError::Empty => Some(Class::Records),
        _ => None,
    }
}

fn records_class(e: &RecordsError) -> Class {
    match e {
        RecordsError::Io { source, .. } if source.kind() == ErrorKind::NotFound => {
            Class::FileNotFound
        }
        _ => Class::Records,
    }
}

fn retrieval_class(e: &RetrievalError) -> Class {
    match e {
        RetrievalError::Model(m) => model_class(m),
        RetrievalError::Image(p) => preprocess_class(p),
        RetrievalError::Io { source, .. } if source.kind() == ErrorKind::NotFound => {
            Class::FileNotFound
        }
        RetrievalError::NoDescriptor { .. } | RetrievalError::DescriptorLength { .. } => {
            Class::Model
        }
        _ => Class::Pairs,
    }
}

fn synth_class(e: &SynthError) -> Class {
    match e {
        // The core keeps only the message of a texture folder's error: its absence is what
        // makes it a `FileNotFoundError`.
        SynthError::TextureDir { path, .. } if !path.exists() => Class::FileNotFound,
        _ => Class::Synth,
    }
}

/// Converts a core error (or any of its families) into the matching relpose exception.
pub fn to_pyerr(e: impl Into<Error>) -> PyErr {
    let e = e.into();
    let message = e.to_string();
    raise_as(&e, message)
}

/// [`to_pyerr`] with a sentence appended that says which argument fixes the error (the core's
/// messages say what was wrong, not how a caller passes values in).
pub fn to_pyerr_with_hint(e: impl Into<Error>, hint: &str) -> PyErr {
    let e = e.into();
    let message = format!("{e}; {hint}");
    raise_as(&e, message)
}

fn raise_as(e: &Error, message: String) -> PyErr {
    match class_of(e) {
        Some(class) => class.err(message),
        None => RelposeError::new_err(message),
    }
}

/// Adds the classes to the extension module (`relpose.errors` re-exports them).
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("RelposeError", py.get_type::<RelposeError>())?;
    for class in Class::ALL {
        m.add(class.spec().name, class.type_object(py)?)?;
    }
    Ok(())
}
