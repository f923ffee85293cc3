//! [`OnnxError`]: why ONNX Runtime could not be found, loaded or run, or a network file could
//! not be loaded: the errors every network (the CNN, XFeat, LighterGlue) shares.

use std::path::PathBuf;

use super::{INSTALL_HINT, MAX_THREADS};

/// Why ONNX Runtime or an ONNX network failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OnnxError {
    /// No ONNX Runtime library was found anywhere.
    #[error("ONNX Runtime was not found ({}); {INSTALL_HINT}", describe_tried(.tried, .last_error.as_deref()))]
    RuntimeNotFound {
        /// The library paths tried.
        tried: Vec<PathBuf>,
        /// The loader's last message.
        last_error: Option<String>,
    },
    /// An explicitly named runtime library does not exist.
    #[error("no ONNX Runtime library at {} ({what}); {INSTALL_HINT}", .path.display())]
    RuntimeMissingAt {
        /// The path.
        path: PathBuf,
        /// Where the path came from.
        what: &'static str,
    },
    /// An explicit runtime library was asked for after another one was loaded.
    #[error("ONNX Runtime is already loaded from {} in this process, so {} cannot be used (one process holds one runtime; start a new process to use another)", .loaded.display(), .asked.display())]
    RuntimeConflict {
        /// The library loaded.
        loaded: PathBuf,
        /// The library asked for.
        asked: PathBuf,
    },
    /// A runtime library exists but could not be loaded.
    #[error("loading ONNX Runtime from {}: {source}; {INSTALL_HINT}", .path.display())]
    RuntimeLoad {
        /// The library.
        path: PathBuf,
        /// The loader's error.
        #[source]
        source: ort::LoadDynamicError,
    },
    /// A runtime library exports ONNX Runtime's entry point, but it does not work.
    #[error("{} is not a working ONNX Runtime library: {reason}; {INSTALL_HINT}", .path.display())]
    RuntimeBroken {
        /// The library.
        path: PathBuf,
        /// What it did wrong.
        reason: String,
    },
    /// ONNX Runtime failed outside of loading a model file.
    #[error("{context}: {source}")]
    Runtime {
        /// What was being done.
        context: String,
        /// The runtime's error.
        #[source]
        source: ort::Error,
    },
    /// A model file is not a loadable ONNX model.
    #[error("{} is not a valid ONNX model: {source}", .path.display())]
    InvalidOnnx {
        /// The file (or `<embedded>/...`).
        path: PathBuf,
        /// The runtime's error.
        #[source]
        source: ort::Error,
    },
    /// A run returned a tensor of an unexpected shape.
    #[error("{file} returned {name} of shape {got:?}, expected {expected}")]
    OutputShape {
        /// `encoder`, `head` or `xfeat`.
        file: &'static str,
        /// The output name.
        name: &'static str,
        /// The shape returned.
        got: Vec<i64>,
        /// The shape expected.
        expected: String,
    },
    /// A thread count is outside 1 to [`MAX_THREADS`].
    #[error("threads must be a whole number from 1 to {MAX_THREADS}, got {threads}")]
    Threads {
        /// The count given.
        threads: i64,
    },
}

fn describe_tried(tried: &[PathBuf], last: Option<&str>) -> String {
    let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    match last {
        Some(e) => format!("tried {}; last error: {e}", list.join(", ")),
        None => format!("tried {}", list.join(", ")),
    }
}
