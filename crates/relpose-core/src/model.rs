//! Siamese relative-pose models on ONNX Runtime: loading and checking a model folder
//! (docs/FORMATS.md: `encoder.onnx` + `head.onnx`, metadata on the encoder), batched encoder
//! and head runs, and the Siamese cache that encodes each distinct image once however many
//! pairs it is in (P pairs over N images cost N encoder runs, not 2P).
//!
//! `ort::Session::run` takes `&mut self`, so each session sits behind a `Mutex`: a [`Model`] is
//! `Send + Sync` and can be shared between threads (runs on one model are serialised; ONNX
//! Runtime parallelises inside each run).

pub(crate) mod runtime;

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{Tensor, ValueType};
use rayon::prelude::*;

use crate::camera::ImageSize;
use crate::pose::{GeometryError, RelativePose};
use crate::preprocess::{self, ChwImage, InputPolicy, PreprocessError, RgbImage};

pub use runtime::{INSTALL_HINT, loaded_library};

/// The model format version this crate reads (`relpose.format`).
pub const FORMAT_VERSION: &str = "1";
/// Metadata key of the format version.
pub const KEY_FORMAT: &str = "relpose.format";
/// Metadata key of the architecture name.
pub const KEY_ARCH: &str = "relpose.arch";
/// Metadata key of the free-text description.
pub const KEY_DESCRIPTION: &str = "relpose.description";

/// The default model's encoder, embedded in the binary.
static DEFAULT_ENCODER: &[u8] =
    include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/default/encoder.onnx"));
/// The default model's head, embedded in the binary.
static DEFAULT_HEAD: &[u8] =
    include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/default/head.onnx"));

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
    /// The caller stopped a run (see [`Model::estimate_pairs_until`]).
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
}

/// The most ONNX Runtime threads a model may be given (`--threads`, `Estimator(threads=)`).
pub const MAX_THREADS: usize = 256;

/// `threads` as a thread count for [`ModelOptions::with_threads`], if it is one from 1 to
/// [`MAX_THREADS`]: the one check of the CLI's `--threads` and the binding's `threads=`.
pub fn check_threads(threads: i64) -> Result<usize, ModelError> {
    usize::try_from(threads)
        .ok()
        .filter(|t| (1..=MAX_THREADS).contains(t))
        .ok_or(ModelError::Threads { threads })
}

fn describe_tried(tried: &[PathBuf], last: Option<&str>) -> String {
    let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    match last {
        Some(e) => format!("tried {}; last error: {e}", list.join(", ")),
        None => format!("tried {}", list.join(", ")),
    }
}

/// How a model is loaded and run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelOptions {
    /// The ONNX Runtime library (file or folder); `None` searches (see [`runtime`](self)).
    /// It must exist, and must be the library already loaded if one is.
    pub runtime_library: Option<PathBuf>,
    /// The host's runtime (file or folder): the Python binding passes the `onnxruntime`
    /// package of the running interpreter. Tried after `ORT_DYLIB_PATH`, before the search;
    /// unlike `runtime_library` it gives way to a library already loaded.
    pub host_runtime_library: Option<PathBuf>,
    /// Threads ONNX Runtime uses inside each run; `None` uses all cores.
    pub threads: Option<usize>,
    /// Images per encoder run (and pairs per head run is 8 times that).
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
        Self { batch_size: batch_size.max(1), ..self }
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

/// What a model says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// Where it was loaded from: the folder, or `embedded default`.
    pub source: String,
    /// `relpose.arch`.
    pub arch: String,
    /// `relpose.description`.
    pub description: String,
    /// The input policy from the metadata.
    pub policy: InputPolicy,
    /// All metadata entries of the encoder.
    pub metadata: HashMap<String, String>,
}

/// The head's raw outputs for one pair, before normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawPose {
    /// Quaternion (w, x, y, z), not normalised.
    pub q: [f64; 4],
    /// Translation, not normalised.
    pub t: [f64; 3],
}

/// An image's embedding, the encoder's output for it (flattened).
#[derive(Debug, Clone, PartialEq)]
pub struct Embedding(pub Vec<f32>);

/// A Siamese relative-pose model: encoder and head sessions plus the input policy.
pub struct Model {
    encoder: Mutex<Session>,
    head: Mutex<Session>,
    info: ModelInfo,
    /// Embedding shape without the batch dimension, as declared (`-1` where dynamic).
    embedding_shape: Vec<i64>,
    batch_size: usize,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("info", &self.info)
            .field("embedding_shape", &self.embedding_shape)
            .finish()
    }
}

impl Model {
    /// Loads a model folder with `encoder.onnx` and `head.onnx`.
    pub fn load(dir: &Path, options: &ModelOptions) -> Result<Self, ModelError> {
        if !dir.is_dir() {
            if dir.is_file() {
                return Err(ModelError::NotAFolder { path: dir.to_path_buf() });
            }
            return Err(ModelError::ModelNotFound { path: dir.to_path_buf() });
        }
        let read = |file: &'static str| {
            let path = dir.join(file);
            if !path.is_file() {
                return Err(ModelError::MissingFile { dir: dir.to_path_buf(), file });
            }
            std::fs::read(&path).map_err(|source| ModelError::Read { path, source })
        };
        let encoder = read("encoder.onnx")?;
        let head = read("head.onnx")?;
        Self::from_parts(&encoder, &head, dir, Some(dir), dir.display().to_string(), options)
    }

    /// The default model embedded in the binary.
    pub fn embedded_default(options: &ModelOptions) -> Result<Self, ModelError> {
        Self::from_bytes(DEFAULT_ENCODER, DEFAULT_HEAD, options)
    }

    /// A model from the bytes of its two ONNX files.
    pub fn from_bytes(
        encoder: &[u8],
        head: &[u8],
        options: &ModelOptions,
    ) -> Result<Self, ModelError> {
        Self::from_parts(
            encoder,
            head,
            Path::new("<embedded>"),
            None,
            "embedded default".to_owned(),
            options,
        )
    }

    /// Loads `path` (a model folder) or the embedded default when `None`.
    pub fn load_or_default(
        path: Option<&Path>,
        options: &ModelOptions,
    ) -> Result<Self, ModelError> {
        match path {
            Some(p) => Self::load(p, options),
            None => Self::embedded_default(options),
        }
    }

    fn from_parts(
        encoder: &[u8],
        head: &[u8],
        dir: &Path,
        data_dir: Option<&Path>,
        source: String,
        options: &ModelOptions,
    ) -> Result<Self, ModelError> {
        let rt = runtime::runtime(
            options.runtime_library.as_deref(),
            options.host_runtime_library.as_deref(),
        )?;
        let enc_path = dir.join("encoder.onnx");
        let head_path = dir.join("head.onnx");
        // The two sessions are built concurrently: for large weights, session creation
        // (parsing, graph optimisation, weight prepacking) is most of a cold start.
        let (encoder, head) = rayon::join(
            || session(&rt.environment, encoder, &enc_path, data_dir, options),
            || session(&rt.environment, head, &head_path, data_dir, options),
        );
        let (encoder, head) = (encoder?, head?);
        let metadata = read_metadata(&encoder, &enc_path)?;
        match metadata.get(KEY_FORMAT).map(|s| s.trim()) {
            Some(FORMAT_VERSION) => {}
            other => {
                return Err(ModelError::FormatVersion {
                    path: enc_path,
                    got: other.map(str::to_owned),
                });
            }
        }
        let policy = InputPolicy::from_metadata(&metadata)
            .map_err(|source| ModelError::Metadata { path: enc_path.clone(), source })?;
        let embedding_shape = check_signatures(&encoder, &head, &policy, &enc_path, &head_path)?;
        let info = ModelInfo {
            source,
            arch: metadata.get(KEY_ARCH).cloned().unwrap_or_default(),
            description: metadata.get(KEY_DESCRIPTION).cloned().unwrap_or_default(),
            policy,
            metadata,
        };
        Ok(Self {
            encoder: Mutex::new(encoder),
            head: Mutex::new(head),
            info,
            embedding_shape,
            batch_size: options.batch_size.max(1),
        })
    }

    /// What the model says about itself.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The input policy images are prepared with.
    pub fn policy(&self) -> &InputPolicy {
        &self.info.policy
    }

    /// Images per encoder run.
    pub fn batch_size(&self) -> usize {
        self.batch_size
    }

    /// Prepares an image per the model's policy.
    pub fn prepare(&self, image: &RgbImage) -> Result<ChwImage, PreprocessError> {
        preprocess::prepare(image, &self.info.policy)
    }

    /// Encodes prepared images in one encoder run. All must have the same size (the model's
    /// input size, or any common size for a `dynamic` model).
    pub fn encode(&self, images: &[&ChwImage]) -> Result<Vec<Embedding>, ModelError> {
        let Some(first) = images.first() else { return Ok(Vec::new()) };
        let size = first.size;
        if let Some(expected) = self.info.policy.size
            && expected != size
        {
            return Err(ModelError::InputSize { expected, got: size });
        }
        if let Some(bad) = images.iter().find(|i| i.size != size) {
            return Err(ModelError::InputSize { expected: size, got: bad.size });
        }
        let n = images.len();
        let plane = 3 * size.width as usize * size.height as usize;
        let mut batch = Vec::with_capacity(n * plane);
        for image in images {
            batch.extend_from_slice(&image.data);
        }
        let shape = [n as i64, 3, i64::from(size.height), i64::from(size.width)];
        let input = Tensor::from_array((shape, batch)).map_err(|source| ModelError::Runtime {
            context: "building the encoder input".into(),
            source,
        })?;
        let mut session = self.encoder.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let outputs = session.run(ort::inputs!["image" => input]).map_err(|source| {
            ModelError::Runtime { context: "running the encoder".into(), source }
        })?;
        let data = output_f32(
            &outputs,
            "encoder",
            "embedding",
            |dims, len| dims.first() == Some(&(n as i64)) && len % n == 0 && len > 0,
            || format!("[{n}, ...]"),
        )?;
        let per = data.len() / n;
        Ok(data.chunks_exact(per).map(|c| Embedding(c.to_vec())).collect())
    }

    /// Runs the head on pairs of embeddings in one run; returns the raw outputs per pair.
    pub fn head_raw(&self, pairs: &[(&Embedding, &Embedding)]) -> Result<Vec<RawPose>, ModelError> {
        let Some(first) = pairs.first() else { return Ok(Vec::new()) };
        let len = first.0.0.len();
        if let Some(expected) = self.embedding_len()
            && expected != len
        {
            return Err(ModelError::EmbeddingSize { expected, got: len });
        }
        let n = pairs.len();
        let mut a = Vec::with_capacity(n * len);
        let mut b = Vec::with_capacity(n * len);
        for (ea, eb) in pairs {
            for e in [ea, eb] {
                if e.0.len() != len {
                    return Err(ModelError::EmbeddingSize { expected: len, got: e.0.len() });
                }
            }
            a.extend_from_slice(&ea.0);
            b.extend_from_slice(&eb.0);
        }
        let shape = self.head_input_shape(n, len);
        let make = |data: Vec<f32>| {
            Tensor::from_array((shape.clone(), data)).map_err(|source| ModelError::Runtime {
                context: "building the head input".into(),
                source,
            })
        };
        let (ta, tb) = (make(a)?, make(b)?);
        let mut session = self.head.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let outputs = session
            .run(ort::inputs!["embedding_a" => ta, "embedding_b" => tb])
            .map_err(|source| ModelError::Runtime { context: "running the head".into(), source })?;
        let extract = |name: &'static str, width: usize| -> Result<Vec<f64>, ModelError> {
            let data = output_f32(
                &outputs,
                "head",
                name,
                |dims, _| dims == [n as i64, width as i64],
                || format!("[{n}, {width}]"),
            )?;
            Ok(data.iter().map(|&v| f64::from(v)).collect())
        };
        let q = extract("q", 4)?;
        let t = extract("t", 3)?;
        Ok(q.chunks_exact(4)
            .zip(t.chunks_exact(3))
            .map(|(q, t)| RawPose { q: [q[0], q[1], q[2], q[3]], t: [t[0], t[1], t[2]] })
            .collect())
    }

    /// Runs the head on pairs of embeddings; outputs normalised with [`RelativePose::from_raw`].
    pub fn head(&self, pairs: &[(&Embedding, &Embedding)]) -> Result<Vec<PoseResult>, ModelError> {
        Ok(self.head_raw(pairs)?.into_iter().map(|r| RelativePose::from_raw(r.q, r.t)).collect())
    }

    /// The relative pose of one pair of images (two encoder inputs in one run, one head run).
    pub fn estimate(&self, a: &RgbImage, b: &RgbImage) -> Result<RelativePose, ModelError> {
        let label = |i: usize| format!("#{i}");
        let pa = self.prepare(a).map_err(|source| ModelError::Image { label: label(0), source })?;
        let pb = self.prepare(b).map_err(|source| ModelError::Image { label: label(1), source })?;
        let emb = if pa.size == pb.size {
            self.encode(&[&pa, &pb])?
        } else {
            let mut e = self.encode(&[&pa])?;
            e.extend(self.encode(&[&pb])?);
            e
        };
        let mut out = self.head(&[(&emb[0], &emb[1])])?;
        out.remove(0).map_err(|source| ModelError::Degenerate { pair: 0, source })
    }

    /// Estimates many pairs over a set of images with the Siamese cache: every image referred
    /// to by a pair is decoded (in parallel) and encoded once, in batches; then the head runs
    /// on the pairs in batches. `pairs` holds indices into `images`.
    ///
    /// With `keep_going`, an image that cannot be read fails only the pairs that use it (they
    /// are reported in [`PairRun::image_failures`]); otherwise the first such image stops the
    /// run with [`ModelError::Image`].
    pub fn estimate_pairs<S: ImageSource>(
        &self,
        images: &[S],
        pairs: &[(usize, usize)],
        keep_going: bool,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PairRun, ModelError> {
        self.estimate_pairs_until(images, pairs, keep_going, &|p| {
            progress(p);
            ControlFlow::Continue(())
        })
    }

    /// [`Model::estimate_pairs`] that its caller can stop: `progress` is called after every
    /// encoder batch and every head batch, and returning `ControlFlow::Break` ends the run
    /// there with [`ModelError::Interrupted`] (the Python binding checks for Ctrl-C so).
    pub fn estimate_pairs_until<S: ImageSource>(
        &self,
        images: &[S],
        pairs: &[(usize, usize)],
        keep_going: bool,
        progress: &(dyn Fn(Progress) -> ControlFlow<()> + Sync),
    ) -> Result<PairRun, ModelError> {
        let started = Instant::now();
        for (i, &(a, b)) in pairs.iter().enumerate() {
            for index in [a, b] {
                if index >= images.len() {
                    return Err(ModelError::PairIndex { pair: i, index, count: images.len() });
                }
            }
        }
        let mut used: Vec<usize> = pairs.iter().flat_map(|&(a, b)| [a, b]).collect();
        used.sort_unstable();
        used.dedup();
        let mut stats =
            RunStats { images_encoded: 0, encoder_runs: 0, head_runs: 0, ..RunStats::default() };
        let mut embeddings: Vec<Option<Embedding>> = vec![None; images.len()];
        let mut failures = Vec::new();
        let total_steps = used.len() + pairs.len();
        let mut done = 0usize;
        for chunk in used.chunks(self.batch_size) {
            let t0 = Instant::now();
            let prepared: Vec<(usize, Result<ChwImage, PreprocessError>)> = chunk
                .par_iter()
                .map(|&i| {
                    (
                        i,
                        images[i]
                            .load()
                            .and_then(|img| preprocess::prepare(&img, &self.info.policy)),
                    )
                })
                .collect();
            stats.decode_s += t0.elapsed().as_secs_f64();
            let mut ok: Vec<(usize, ChwImage)> = Vec::with_capacity(prepared.len());
            for (i, result) in prepared {
                match result {
                    Ok(chw) => ok.push((i, chw)),
                    Err(source) if keep_going => failures.push(ImageFailure {
                        index: i,
                        label: images[i].label(),
                        error: source,
                    }),
                    Err(source) => {
                        return Err(ModelError::Image { label: images[i].label(), source });
                    }
                }
            }
            let t1 = Instant::now();
            // Group by size: a fixed-size model gives one group; a dynamic one may give more.
            let mut groups: Vec<(ImageSize, Vec<usize>)> = Vec::new();
            for (k, (_, chw)) in ok.iter().enumerate() {
                match groups.iter_mut().find(|(s, _)| *s == chw.size) {
                    Some((_, members)) => members.push(k),
                    None => groups.push((chw.size, vec![k])),
                }
            }
            for (_, members) in groups {
                let batch: Vec<&ChwImage> = members.iter().map(|&k| &ok[k].1).collect();
                let encoded = self.encode(&batch)?;
                stats.encoder_runs += 1;
                stats.images_encoded += encoded.len();
                for (&k, e) in members.iter().zip(encoded) {
                    embeddings[ok[k].0] = Some(e);
                }
            }
            stats.encode_s += t1.elapsed().as_secs_f64();
            done += chunk.len();
            if progress(Progress { done, total: total_steps }).is_break() {
                return Err(ModelError::Interrupted { done, total: total_steps });
            }
        }
        let t2 = Instant::now();
        let mut estimates: Vec<PairOutcome> = Vec::with_capacity(pairs.len());
        let head_batch = self.batch_size * 8;
        let mut runnable: Vec<usize> = Vec::new();
        for (i, &(a, b)) in pairs.iter().enumerate() {
            if embeddings[a].is_some() && embeddings[b].is_some() {
                runnable.push(i);
                estimates.push(PairOutcome::Failed(PairFailure::Pending));
            } else {
                let missing = if embeddings[a].is_none() { a } else { b };
                estimates.push(PairOutcome::Failed(PairFailure::Image { index: missing }));
            }
        }
        for chunk in runnable.chunks(head_batch) {
            let batch: Vec<(&Embedding, &Embedding)> = chunk
                .iter()
                .filter_map(|&i| {
                    let (a, b) = pairs[i];
                    Some((embeddings[a].as_ref()?, embeddings[b].as_ref()?))
                })
                .collect();
            let poses = self.head(&batch)?;
            stats.head_runs += 1;
            for (&i, pose) in chunk.iter().zip(poses) {
                estimates[i] = match pose {
                    Ok(p) => PairOutcome::Estimated(p),
                    Err(e) => PairOutcome::Failed(PairFailure::Degenerate(e)),
                };
            }
            done += chunk.len();
            if progress(Progress { done, total: total_steps }).is_break() {
                return Err(ModelError::Interrupted { done, total: total_steps });
            }
        }
        stats.head_s = t2.elapsed().as_secs_f64();
        stats.total_s = started.elapsed().as_secs_f64();
        Ok(PairRun { estimates, image_failures: failures, stats })
    }

    /// Naive per-pair inference (no cache): for each pair, decode and encode both images,
    /// then run the head. For comparison with [`Model::estimate_pairs`]; costs 2P encodings.
    pub fn estimate_pairs_naive<S: ImageSource>(
        &self,
        images: &[S],
        pairs: &[(usize, usize)],
    ) -> Result<Vec<RelativePose>, ModelError> {
        let mut out = Vec::with_capacity(pairs.len());
        for (i, &(a, b)) in pairs.iter().enumerate() {
            for index in [a, b] {
                if index >= images.len() {
                    return Err(ModelError::PairIndex { pair: i, index, count: images.len() });
                }
            }
            let load = |k: usize| {
                images[k]
                    .load()
                    .map_err(|source| ModelError::Image { label: images[k].label(), source })
            };
            let (ia, ib) = rayon::join(|| load(a), || load(b));
            let pose = self.estimate(&ia?, &ib?).map_err(|e| match e {
                ModelError::Degenerate { source, .. } => ModelError::Degenerate { pair: i, source },
                other => other,
            })?;
            out.push(pose);
        }
        Ok(out)
    }

    fn embedding_len(&self) -> Option<usize> {
        let dims = &self.embedding_shape;
        if dims.iter().all(|&d| d > 0) {
            Some(dims.iter().map(|&d| d as usize).product())
        } else {
            None
        }
    }

    fn head_input_shape(&self, n: usize, len: usize) -> Vec<i64> {
        let mut shape = vec![n as i64];
        if self.embedding_len() == Some(len) && !self.embedding_shape.is_empty() {
            shape.extend_from_slice(&self.embedding_shape);
        } else {
            shape.push(len as i64);
        }
        shape
    }
}

/// A normalised head output, or why it could not be normalised.
pub type PoseResult = Result<RelativePose, GeometryError>;

/// Something [`Model::estimate_pairs`] can read an image from.
pub trait ImageSource: Sync {
    /// The decoded RGB image.
    fn load(&self) -> Result<RgbImage, PreprocessError>;
    /// How to name it in messages.
    fn label(&self) -> String;
}

impl ImageSource for PathBuf {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        preprocess::load_rgb(self)
    }
    fn label(&self) -> String {
        self.display().to_string()
    }
}

impl ImageSource for &Path {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        preprocess::load_rgb(self)
    }
    fn label(&self) -> String {
        self.display().to_string()
    }
}

impl ImageSource for RgbImage {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        Ok(self.clone())
    }
    fn label(&self) -> String {
        format!("{}x{} array", self.width(), self.height())
    }
}

/// Progress of [`Model::estimate_pairs`]: images encoded plus pairs estimated so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Steps done.
    pub done: usize,
    /// All steps: distinct images plus pairs.
    pub total: usize,
}

/// Why a pair got no estimate.
#[derive(Debug)]
#[non_exhaustive]
pub enum PairFailure {
    /// One of its images could not be read (index into the images).
    Image {
        /// The image's index.
        index: usize,
    },
    /// The model's output was degenerate.
    Degenerate(GeometryError),
    /// Not run yet (never returned by a finished run).
    Pending,
}

/// The result for one pair.
#[derive(Debug)]
pub enum PairOutcome {
    /// The estimated relative pose.
    Estimated(RelativePose),
    /// No estimate, and why.
    Failed(PairFailure),
}

impl PairOutcome {
    /// The pose, if estimated.
    pub fn pose(&self) -> Option<&RelativePose> {
        match self {
            Self::Estimated(p) => Some(p),
            Self::Failed(_) => None,
        }
    }
}

/// An image that could not be read during a `keep_going` run.
#[derive(Debug)]
pub struct ImageFailure {
    /// The image's index.
    pub index: usize,
    /// Its label (path).
    pub label: String,
    /// What went wrong.
    pub error: PreprocessError,
}

/// Counts and timings of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RunStats {
    /// Images encoded (each distinct image once).
    pub images_encoded: usize,
    /// Encoder runs (batches).
    pub encoder_runs: usize,
    /// Head runs (batches).
    pub head_runs: usize,
    /// Seconds decoding and preparing images.
    pub decode_s: f64,
    /// Seconds in the encoder.
    pub encode_s: f64,
    /// Seconds in the head.
    pub head_s: f64,
    /// Seconds for the whole run.
    pub total_s: f64,
}

/// What [`Model::estimate_pairs`] returns.
#[derive(Debug)]
pub struct PairRun {
    /// One outcome per pair, in the order of the pairs.
    pub estimates: Vec<PairOutcome>,
    /// Images that could not be read (only with `keep_going`).
    pub image_failures: Vec<ImageFailure>,
    /// Counts and timings.
    pub stats: RunStats,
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
) -> Result<Session, ModelError> {
    let threads = options
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    let ctx = |what: &str| format!("configuring the session for {} ({what})", path.display());
    let builder = Session::builder(env)
        .map_err(|source| ModelError::Runtime { context: ctx("builder"), source })?
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(|e| ModelError::Runtime { context: ctx("optimisation level"), source: e.into() })?
        .with_intra_threads(threads.max(1))
        .map_err(|e| ModelError::Runtime { context: ctx("threads"), source: e.into() })?
        .with_inter_threads(1)
        .map_err(|e| ModelError::Runtime { context: ctx("threads"), source: e.into() })?;
    let data_dir = data_dir
        .and_then(|d| std::path::absolute(d).ok())
        .and_then(|d| d.to_str().map(str::to_owned))
        .unwrap_or_else(|| NO_FOLDER.to_owned());
    let builder = builder
        .with_config_entry("session.model_external_initializers_file_folder_path", &data_dir)
        .map_err(|e| ModelError::Runtime {
            context: ctx("external data folder"),
            source: e.into(),
        })?;
    let mut builder = builder;
    builder
        .commit_from_memory(bytes)
        .map_err(|source| ModelError::InvalidOnnx { path: path.to_path_buf(), source })
}

/// The `f32` output `name` of one run of `file` (`encoder`, `head`, `xfeat`), refused with
/// [`ModelError::OutputShape`] unless `shape_ok(dims, len)` holds (`expected` says what
/// would have).
pub(crate) fn output_f32<'o>(
    outputs: &'o ort::session::SessionOutputs<'_>,
    file: &'static str,
    name: &'static str,
    shape_ok: impl FnOnce(&[i64], usize) -> bool,
    expected: impl FnOnce() -> String,
) -> Result<&'o [f32], ModelError> {
    let missing =
        || ModelError::OutputShape { file, name, got: vec![], expected: "an output".into() };
    let (shape, data) =
        outputs.get(name).ok_or_else(missing)?.try_extract_tensor::<f32>().map_err(|source| {
            ModelError::Runtime { context: format!("reading the {file} output {name}"), source }
        })?;
    let dims: Vec<i64> = shape.iter().copied().collect();
    if !shape_ok(&dims, data.len()) {
        return Err(ModelError::OutputShape { file, name, got: dims, expected: expected() });
    }
    Ok(data)
}

fn read_metadata(session: &Session, path: &Path) -> Result<HashMap<String, String>, ModelError> {
    let ctx = || format!("reading the metadata of {}", path.display());
    let meta =
        session.metadata().map_err(|source| ModelError::Runtime { context: ctx(), source })?;
    let keys =
        meta.custom_keys().map_err(|source| ModelError::Runtime { context: ctx(), source })?;
    Ok(keys.into_iter().filter_map(|k| meta.custom(&k).map(|v| (k, v))).collect())
}

fn describe(t: &ValueType) -> String {
    match t {
        ValueType::Tensor { ty, shape, .. } => {
            let dims: Vec<String> =
                shape.iter().map(|d| if *d < 0 { "?".to_owned() } else { d.to_string() }).collect();
            format!("{} [{}]", format!("{ty:?}").to_lowercase(), dims.join(", "))
        }
        other => format!("{other:?}"),
    }
}

fn tensor_f32_dims(t: &ValueType) -> Option<Vec<i64>> {
    match t {
        ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => {
            Some(shape.iter().copied().collect())
        }
        _ => None,
    }
}

/// Checks names, types and shapes against docs/FORMATS.md; returns the embedding shape
/// without the batch dimension.
fn check_signatures(
    encoder: &Session,
    head: &Session,
    policy: &InputPolicy,
    enc_path: &Path,
    head_path: &Path,
) -> Result<Vec<i64>, ModelError> {
    let sig = |path: &Path, what: String, expected: String, got: String| ModelError::Signature {
        path: path.to_path_buf(),
        what,
        expected,
        got,
    };
    let names = |outlets: &[ort::value::Outlet]| -> String {
        let n: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
        format!("[{}]", n.join(", "))
    };
    // Encoder: one input `image` float32 [N, 3, H, W].
    let inputs = encoder.inputs();
    if inputs.len() != 1 || inputs[0].name() != "image" {
        return Err(sig(
            enc_path,
            "the inputs".into(),
            "one input named `image`".into(),
            names(inputs),
        ));
    }
    let image = &inputs[0];
    let expected_image = match policy.size {
        Some(s) => format!("float32 [N, 3, {}, {}] (relpose.input_size is {s})", s.height, s.width),
        None => "float32 [N, 3, H, W]".to_owned(),
    };
    let dims = tensor_f32_dims(image.dtype()).ok_or_else(|| {
        sig(enc_path, "input `image`".into(), expected_image.clone(), describe(image.dtype()))
    })?;
    let size_ok = match policy.size {
        Some(s) => {
            dims.len() == 4
                && dims[1] == 3
                && (dims[2] == i64::from(s.height) || dims[2] < 0)
                && (dims[3] == i64::from(s.width) || dims[3] < 0)
        }
        None => dims.len() == 4 && dims[1] == 3,
    };
    if !size_ok {
        return Err(sig(enc_path, "input `image`".into(), expected_image, describe(image.dtype())));
    }
    let outputs = encoder.outputs();
    let Some(embedding) = outputs.iter().find(|o| o.name() == "embedding") else {
        return Err(sig(
            enc_path,
            "the outputs".into(),
            "an output named `embedding`".into(),
            names(outputs),
        ));
    };
    let emb_dims =
        tensor_f32_dims(embedding.dtype()).filter(|d| d.len() >= 2).ok_or_else(|| {
            sig(
                enc_path,
                "output `embedding`".into(),
                "float32 [N, ...]".into(),
                describe(embedding.dtype()),
            )
        })?;
    let emb_rest: Vec<i64> = emb_dims[1..].to_vec();

    // Head: inputs `embedding_a`, `embedding_b` shaped as the embedding; outputs q [N, 4], t [N, 3].
    let hin = head.inputs();
    let mut head_names: Vec<&str> = hin.iter().map(|o| o.name()).collect();
    head_names.sort_unstable();
    if head_names != ["embedding_a", "embedding_b"] {
        return Err(sig(
            head_path,
            "the inputs".into(),
            "`embedding_a` and `embedding_b`".into(),
            names(hin),
        ));
    }
    let mut known_rest = emb_rest.clone();
    for input in hin {
        let d = tensor_f32_dims(input.dtype()).filter(|d| d.len() == emb_dims.len()).ok_or_else(
            || {
                sig(
                    head_path,
                    format!("input `{}`", input.name()),
                    format!(
                        "float32 shaped as the encoder's embedding {}",
                        describe(embedding.dtype())
                    ),
                    describe(input.dtype()),
                )
            },
        )?;
        for (k, (&h, e)) in d[1..].iter().zip(known_rest.iter_mut()).enumerate() {
            if h >= 0 && *e >= 0 && h != *e {
                return Err(sig(
                    head_path,
                    format!("input `{}` dimension {}", input.name(), k + 1),
                    format!("{} (the encoder's embedding {})", e, describe(embedding.dtype())),
                    describe(input.dtype()),
                ));
            }
            if *e < 0 {
                *e = h;
            }
        }
    }
    let hout = head.outputs();
    for (name, width) in [("q", 4), ("t", 3)] {
        let Some(o) = hout.iter().find(|o| o.name() == name) else {
            return Err(sig(
                head_path,
                "the outputs".into(),
                "outputs named `q` and `t`".into(),
                names(hout),
            ));
        };
        let ok =
            tensor_f32_dims(o.dtype()).is_some_and(|d| d.len() == 2 && (d[1] == width || d[1] < 0));
        if !ok {
            return Err(sig(
                head_path,
                format!("output `{name}`"),
                format!("float32 [N, {width}]"),
                describe(o.dtype()),
            ));
        }
    }
    Ok(known_rest)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
