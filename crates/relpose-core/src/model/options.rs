//! How a model is loaded and run: [`ModelOptions`] (the runtime library, threads, the
//! input policy) and the encoder batch size.

use std::path::PathBuf;

use super::error::ModelError;

/// The most images one encoder run may take: 1,024 images of 227x227 are 633 MB of input.
pub const MAX_BATCH_SIZE: usize = 1024;

/// `batch` as an encoder batch size for [`ModelOptions::with_batch_size`], if it is one from 1
/// to [`MAX_BATCH_SIZE`]: the one check of the CLI's `--batch` and the binding's `batch_size=`.
pub fn check_batch_size(batch: i128) -> Result<usize, ModelError> {
    usize::try_from(batch)
        .ok()
        .filter(|b| (1..=MAX_BATCH_SIZE).contains(b))
        .ok_or_else(|| ModelError::BatchSize { batch: batch.to_string() })
}

/// How a model is loaded and run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelOptions {
    /// The ONNX Runtime library (file or folder); `None` searches (see [`crate::onnx`]).
    /// It must exist, and must be the library already loaded if one is.
    pub runtime_library: Option<PathBuf>,
    /// The host's runtime (file or folder): the Python binding passes the `onnxruntime`
    /// package of the running interpreter. Tried after `ORT_DYLIB_PATH`, before the search;
    /// unlike `runtime_library` it gives way to a library already loaded.
    pub host_runtime_library: Option<PathBuf>,
    /// Threads ONNX Runtime uses inside each run; `None` uses all cores.
    pub threads: Option<usize>,
    /// Images per encoder run (and pairs per head run is [`super::HEAD_BATCH_FACTOR`] times
    /// that).
    pub batch_size: usize,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self { runtime_library: None, host_runtime_library: None, threads: None, batch_size: 16 }
    }
}

impl ModelOptions {
    /// These options with `threads` runtime threads.
    pub fn with_threads(self, threads: usize) -> Self {
        Self { threads: Some(threads), ..self }
    }

    /// These options with another encoder batch size (at least 1).
    pub fn with_batch_size(self, batch_size: usize) -> Self {
        Self { batch_size, ..self }
    }

    /// These options with an explicit runtime library.
    pub fn with_runtime_library(self, path: impl Into<PathBuf>) -> Self {
        Self { runtime_library: Some(path.into()), ..self }
    }

    /// These options with the host's runtime library (see [`ModelOptions::host_runtime_library`]).
    pub fn with_host_runtime_library(self, path: impl Into<PathBuf>) -> Self {
        Self { host_runtime_library: Some(path.into()), ..self }
    }
}
