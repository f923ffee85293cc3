//! [`ModelError`]: why a model could not be found, loaded, checked or run.

use std::path::PathBuf;

use crate::camera::ImageSize;
use crate::pose::GeometryError;
use crate::preprocess::PreprocessError;

use super::format::FORMAT_VERSION;
use super::options::MAX_BATCH_SIZE;
use crate::onnx::{INSTALL_HINT, MAX_THREADS};

/// Why a model could not be loaded or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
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
    /// The caller stopped a run (see [`super::Model::estimate_pairs_until`]).
    #[error("interrupted after {done} of {total} steps")]
    Interrupted {
        /// Images encoded plus pairs estimated when it stopped.
        done: usize,
        /// All steps of the run.
        total: usize,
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
    /// The model folder does not exist.
    #[error("model folder {} does not exist", .path.display())]
    ModelNotFound {
        /// The folder.
        path: PathBuf,
    },
    /// A file was given where a model folder is expected.
    #[error("{} is a file; a model is a folder with encoder.onnx and head.onnx", .path.display())]
    NotAFolder {
        /// The file.
        path: PathBuf,
    },
    /// A file of the model folder is missing.
    #[error("model folder {} lacks {file} (a model is a folder with encoder.onnx and head.onnx)", .dir.display())]
    MissingFile {
        /// The folder.
        dir: PathBuf,
        /// The missing file name.
        file: &'static str,
    },
    /// A model file could not be read.
    #[error("reading {}: {source}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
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
    /// The encoder's metadata does not describe a relpose model.
    #[error("{}: {source}", .path.display())]
    Metadata {
        /// The encoder file.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: PreprocessError,
    },
    /// The model format version is not one this crate reads.
    #[error("{}: relpose.format is {got:?}, this relpose reads format {FORMAT_VERSION}", .path.display())]
    FormatVersion {
        /// The encoder file.
        path: PathBuf,
        /// The version found (`None` when absent).
        got: Option<String>,
    },
    /// A model input or output is missing, misnamed or has the wrong type or shape.
    #[error("{}: {what} should be {expected}, found {got}", .path.display())]
    Signature {
        /// The file.
        path: PathBuf,
        /// The input or output concerned.
        what: String,
        /// What docs/FORMATS.md requires.
        expected: String,
        /// What the file declares.
        got: String,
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
    /// A prepared image does not have the size the encoder takes.
    #[error("prepared image is {got}, the encoder takes {expected}")]
    InputSize {
        /// The encoder's size.
        expected: ImageSize,
        /// The image's size.
        got: ImageSize,
    },
    /// Embeddings of different lengths were given to the head.
    #[error("embedding has {got} values, the head takes {expected}")]
    EmbeddingSize {
        /// The expected length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An embedding of another shape than a map of the model's channels was given to a head
    /// that takes maps of any size (a flattened map, or another model's).
    #[error(
        "embedding has shape [{got}], the head takes maps shaped [{expected}] (pass the maps as \
         the encoder gave them: a flattened one has lost its size)"
    )]
    EmbeddingShape {
        /// The declared shape (`?` where any size).
        expected: String,
        /// The shape given.
        got: String,
    },
    /// An image could not be read or prepared.
    #[error("image {label}: {source}")]
    Image {
        /// The image's path or index.
        label: String,
        /// What went wrong.
        #[source]
        source: PreprocessError,
    },
    /// A pair refers to an image index out of range.
    #[error("pair {pair} refers to image {index}, but there are {count} images")]
    PairIndex {
        /// The pair's position.
        pair: usize,
        /// The bad index.
        index: usize,
        /// The number of images.
        count: usize,
    },
    /// The model produced a degenerate pose (zero or non-finite quaternion or translation).
    #[error("the model's output for pair {pair} is degenerate: {source}")]
    Degenerate {
        /// The pair's position.
        pair: usize,
        /// The geometric problem.
        #[source]
        source: GeometryError,
    },
    /// A thread count is outside 1 to [`MAX_THREADS`].
    #[error("threads must be a whole number from 1 to {MAX_THREADS}, got {threads}")]
    Threads {
        /// The count given.
        threads: i64,
    },
    /// An encoder batch size is outside 1 to [`MAX_BATCH_SIZE`].
    #[error("the batch size must be a whole number from 1 to {MAX_BATCH_SIZE}, got {batch}")]
    BatchSize {
        /// The size given, as a number's text (it may not fit any integer type).
        batch: String,
    },
}

fn describe_tried(tried: &[PathBuf], last: Option<&str>) -> String {
    let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    match last {
        Some(e) => format!("tried {}; last error: {e}", list.join(", ")),
        None => format!("tried {}", list.join(", ")),
    }
}
