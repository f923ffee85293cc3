//! [`ModelError`]: why a model could not be found, loaded, checked or run.

use std::path::PathBuf;

use crate::camera::ImageSize;
use crate::pose::GeometryError;
use crate::preprocess::PreprocessError;

use super::batch::MAX_BATCH_SIZE;
use super::format::FORMAT_VERSION;

/// Why a model could not be loaded or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// ONNX Runtime could not be found, loaded or run, or a network file is not valid ONNX.
    #[error(transparent)]
    Onnx(#[from] crate::onnx::OnnxError),
    /// The caller stopped a run (see [`super::Model::estimate_pairs_until`]).
    #[error("interrupted after {done} of {total} steps")]
    Interrupted {
        /// Images encoded plus pairs estimated when it stopped.
        done: usize,
        /// All steps of the run.
        total: usize,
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
    /// An encoder batch size is outside 1 to [`MAX_BATCH_SIZE`].
    #[error("the batch size must be a whole number from 1 to {MAX_BATCH_SIZE}, got {batch}")]
    BatchSize {
        /// The size given, as a number's text (it may not fit any integer type).
        batch: String,
    },
}
