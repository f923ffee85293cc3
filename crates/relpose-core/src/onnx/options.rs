//! How a network is loaded and run ([`ModelOptions`]).

use std::path::PathBuf;

/// How a network is loaded and run: the runtime library, its threads, and the CNN's encoder
/// batch.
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
    /// Images per encoder run (and pairs per head run is [`crate::model::HEAD_BATCH_FACTOR`] times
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
