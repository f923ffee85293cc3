//! ONNX Runtime, shared by the Siamese CNN ([`crate::model`]) and the learned features
//! ([`crate::features`]): finding and loading the runtime library once per process
//! (`onnx/runtime.rs`; the places it looks, in order, are in docs/INFERENCE.md), the thread
//! count a session may be given ([`check_threads`]), building a session from the bytes of an
//! ONNX file, and reading a session's metadata and `f32` outputs.

mod error;
mod options;
mod runtime;

use std::collections::HashMap;
use std::path::Path;

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;

pub use error::OnnxError;
pub use options::ModelOptions;
pub(crate) use runtime::runtime;
pub use runtime::{INSTALL_HINT, loaded_library};

/// The most ONNX Runtime threads a model may be given (`--threads`, `Estimator(threads=)`).
pub const MAX_THREADS: usize = 256;

/// `threads` as a thread count for [`ModelOptions::with_threads`], if it is one from 1 to
/// [`MAX_THREADS`]: the one check of the CLI's `--threads` and the binding's `threads=`.
pub fn check_threads(threads: i64) -> Result<usize, OnnxError> {
    usize::try_from(threads)
        .ok()
        .filter(|t| (1..=MAX_THREADS).contains(t))
        .ok_or(OnnxError::Threads { threads })
}

/// Where nothing can exist: external data of a model given as bytes resolves under it.
#[cfg(unix)]
const NO_FOLDER: &str = "/dev/null";
#[cfg(not(unix))]
const NO_FOLDER: &str = "NUL";

/// A session from the bytes of an ONNX file. Tensors stored outside the file ("external
/// data") are read only from `data_dir` (the model folder; ONNX Runtime refuses absolute
/// locations and ones that leave it): without this, a model given as bytes would read them
/// from the working directory. Without a folder, no external data can be read.
pub(crate) fn session(
    env: &ort::environment::Environment,
    bytes: &[u8],
    path: &Path,
    data_dir: Option<&Path>,
    options: &ModelOptions,
) -> Result<Session, OnnxError> {
    let threads = options
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    let ctx = |what: &str| format!("configuring the session for {} ({what})", path.display());
    let builder = Session::builder(env)
        .map_err(|source| OnnxError::Runtime { context: ctx("builder"), source })?
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(|e| OnnxError::Runtime { context: ctx("optimisation level"), source: e.into() })?
        .with_intra_threads(threads.max(1))
        .map_err(|e| OnnxError::Runtime { context: ctx("threads"), source: e.into() })?
        .with_inter_threads(1)
        .map_err(|e| OnnxError::Runtime { context: ctx("threads"), source: e.into() })?;
    let data_dir = data_dir
        .and_then(|d| std::path::absolute(d).ok())
        .and_then(|d| d.to_str().map(str::to_owned))
        .unwrap_or_else(|| NO_FOLDER.to_owned());
    let builder = builder
        .with_config_entry("session.model_external_initializers_file_folder_path", &data_dir)
        .map_err(|e| OnnxError::Runtime {
            context: ctx("external data folder"),
            source: e.into(),
        })?;
    let mut builder = builder;
    builder
        .commit_from_memory(bytes)
        .map_err(|source| OnnxError::InvalidOnnx { path: path.to_path_buf(), source })
}

/// The `f32` output `name` of one run of `file` (`encoder`, `head`, `xfeat`), refused with
/// [`OnnxError::OutputShape`] unless `shape_ok(dims, len)` holds (`expected` says what
/// would have).
pub(crate) fn output_f32<'o>(
    outputs: &'o ort::session::SessionOutputs<'_>,
    file: &'static str,
    name: &'static str,
    shape_ok: impl FnOnce(&[i64], usize) -> bool,
    expected: impl FnOnce() -> String,
) -> Result<&'o [f32], OnnxError> {
    let missing =
        || OnnxError::OutputShape { file, name, got: vec![], expected: "an output".into() };
    let (shape, data) =
        outputs.get(name).ok_or_else(missing)?.try_extract_tensor::<f32>().map_err(|source| {
            OnnxError::Runtime { context: format!("reading the {file} output {name}"), source }
        })?;
    let dims: Vec<i64> = shape.iter().copied().collect();
    if !shape_ok(&dims, data.len()) {
        return Err(OnnxError::OutputShape { file, name, got: dims, expected: expected() });
    }
    Ok(data)
}

/// The custom metadata of a session (every key with its value).
pub(crate) fn read_metadata(
    session: &Session,
    path: &Path,
) -> Result<HashMap<String, String>, OnnxError> {
    let ctx = || format!("reading the metadata of {}", path.display());
    let meta =
        session.metadata().map_err(|source| OnnxError::Runtime { context: ctx(), source })?;
    let keys =
        meta.custom_keys().map_err(|source| OnnxError::Runtime { context: ctx(), source })?;
    Ok(keys.into_iter().filter_map(|k| meta.custom(&k).map(|v| (k, v))).collect())
}
