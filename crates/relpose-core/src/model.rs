//! Siamese relative-pose models on ONNX Runtime: loading and checking a model folder
//! (docs/FORMATS.md: `encoder.onnx` + `head.onnx`, metadata on the encoder), batched encoder
//! and head runs, and the Siamese cache that encodes each distinct image once however many
//! pairs it is in (P pairs over N images cost N encoder runs, not 2P).
//!
//! The parts, one file each: [`ModelError`] (`model/error.rs`); the folder format and every
//! metadata key ([`format`]); the encoder batch size (`model/batch.rs`); the signature checks
//! (`model/signature.rs`); the Siamese cache over many images and pairs
//! ([`Model::estimate_pairs`], `model/cache.rs`). This file holds [`Model`] itself: loading,
//! one encoder run, one head run. The runtime and the sessions it runs on are
//! [`crate::onnx`]'s.
//!
//! `ort::Session::run` takes `&mut self`, so each session sits behind a `Mutex`: a [`Model`] is
//! `Send + Sync` and can be shared between threads (runs on one model are serialised; ONNX
//! Runtime parallelises inside each run).

mod batch;
mod cache;
mod error;
pub mod format;
mod signature;

use std::path::Path;
use std::sync::Mutex;

use ort::session::Session;
use ort::value::Tensor;

use crate::onnx::{output_f32, read_metadata, session};
use crate::pose::{GeometryError, RelativePose};
use crate::preprocess::{self, ChwImage, InputPolicy, PreprocessError, RgbImage};

pub use crate::onnx::{MAX_THREADS, ModelOptions, OnnxError, check_threads, loaded_library};
pub use batch::{MAX_BATCH_SIZE, check_batch_size};
pub use cache::{CacheOptions, PairFailure, PairOutcome, PairRun, RunStats};
pub use error::ModelError;
pub use format::{
    ENCODER_FILE, FORMAT_VERSION, HEAD_FILE, KEY_ARCH, KEY_DESCRIPTION, KEY_FORMAT, ModelInfo,
};
use signature::{check_signatures, dims_text};

/// The head's raw outputs for one pair, before normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawPose {
    /// Quaternion (w, x, y, z), not normalised.
    pub q: [f64; 4],
    /// Translation, not normalised.
    pub t: [f64; 3],
}

/// An image's embedding, the encoder's output for it: its values (flattened, row-major)
/// and its shape without the batch dimension (`[D]` for a vector, `[C, h, w]` for a map).
#[derive(Debug, Clone, PartialEq)]
pub struct Embedding {
    values: Vec<f32>,
    shape: Vec<usize>,
}

impl Embedding {
    /// A flat embedding of `values.len()` values (shape `[D]`).
    pub fn flat(values: Vec<f32>) -> Self {
        let shape = vec![values.len()];
        Self { values, shape }
    }

    /// An embedding of the given shape; `None` if the shape's product is not the length.
    pub fn with_shape(values: Vec<f32>, shape: Vec<usize>) -> Option<Self> {
        (shape.iter().product::<usize>() == values.len() && !shape.is_empty())
            .then_some(Self { values, shape })
    }

    /// The values, flattened row-major.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// The shape without the batch dimension.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The values, consumed.
    pub fn into_values(self) -> Vec<f32> {
        self.values
    }
}

/// Pairs per head run for each image per encoder run (the head is much cheaper than the
/// encoder, so it takes larger batches).
pub const HEAD_BATCH_FACTOR: usize = 8;

/// For a model whose embeddings are maps of any size (a flow head), the most
/// `pairs x positions of map a x positions of map b` of one head run: such a head compares
/// every position of one map with every position of the other, so its memory grows with that
/// product (2^25 is 128 MiB of similarities; two 1536x1024 photographs give 64x42 maps, 4
/// pairs per run; 227x227 images 14x14 maps, 873).
pub const HEAD_SIMILARITY_BUDGET: usize = 1 << 25;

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
        let (encoder, head) = format::read_folder(dir)?;
        Self::from_parts(&encoder, &head, dir, Some(dir), dir.display().to_string(), options)
    }

    /// The default model embedded in the binary.
    pub fn embedded_default(options: &ModelOptions) -> Result<Self, ModelError> {
        Self::from_bytes(format::DEFAULT_ENCODER, format::DEFAULT_HEAD, options)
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
        let batch_size = check_batch_size(i128::try_from(options.batch_size).unwrap_or(i128::MAX))?;
        let rt = crate::onnx::runtime(
            options.runtime_library.as_deref(),
            options.host_runtime_library.as_deref(),
        )?;
        let enc_path = dir.join(ENCODER_FILE);
        let head_path = dir.join(HEAD_FILE);
        // The two sessions are built concurrently: for large weights, session creation
        // (parsing, graph optimisation, weight prepacking) is most of a cold start.
        let (encoder, head) = rayon::join(
            || session(&rt.environment, encoder, &enc_path, data_dir, options),
            || session(&rt.environment, head, &head_path, data_dir, options),
        );
        let (encoder, head) = (encoder?, head?);
        let metadata = read_metadata(&encoder, &enc_path)?;
        let info = ModelInfo::from_metadata(source, metadata, &enc_path)?;
        let embedding_shape =
            check_signatures(&encoder, &head, &info.policy, &enc_path, &head_path)?;
        Ok(Self {
            encoder: Mutex::new(encoder),
            head: Mutex::new(head),
            info,
            embedding_shape,
            batch_size,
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

    /// Pairs per head run: [`HEAD_BATCH_FACTOR`] times [`Model::batch_size`].
    pub fn head_batch_size(&self) -> usize {
        self.batch_size * HEAD_BATCH_FACTOR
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
        let input = Tensor::from_array((shape, batch)).map_err(|source| OnnxError::Runtime {
            context: "building the encoder input".into(),
            source,
        })?;
        let mut session = self.encoder.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let outputs = session.run(ort::inputs!["image" => input]).map_err(|source| {
            OnnxError::Runtime { context: "running the encoder".into(), source }
        })?;
        let data = output_f32(
            &outputs,
            "encoder",
            "embedding",
            |dims, len| dims.first() == Some(&(n as i64)) && len % n == 0 && len > 0,
            || format!("[{n}, ...]"),
        )?;
        let per = data.len() / n;
        let dims = self.embedding_dims(&outputs, per)?;
        Ok(data
            .chunks_exact(per)
            .map(|c| Embedding { values: c.to_vec(), shape: dims.clone() })
            .collect())
    }

    /// The shape of one embedding in the encoder's output: its own dimensions for a map of
    /// any size, else the declared ones (or `[per]`).
    fn embedding_dims(
        &self,
        outputs: &ort::session::SessionOutputs<'_>,
        per: usize,
    ) -> Result<Vec<usize>, ModelError> {
        if !self.takes_maps_of_any_size() {
            return Ok(match self.embedding_len() {
                Some(len) if len == per => {
                    self.embedding_shape.iter().map(|&d| d as usize).collect()
                }
                _ => vec![per],
            });
        }
        let got = outputs
            .get("embedding")
            .map(|v| v.shape().iter().copied().collect::<Vec<i64>>())
            .unwrap_or_default();
        let dims: Vec<usize> = got.iter().skip(1).map(|&d| d.max(0) as usize).collect();
        if got.len() != self.embedding_shape.len() + 1 || dims.iter().product::<usize>() != per {
            return Err(OnnxError::OutputShape {
                file: "encoder",
                name: "embedding",
                got,
                expected: format!("[N, {}]", dims_text(&self.embedding_shape)),
            }
            .into());
        }
        Ok(dims)
    }

    /// Whether the embeddings are feature maps whose size follows the image's (a `dynamic`
    /// model with a map head): the head then takes each pair's maps at their own sizes.
    pub fn takes_maps_of_any_size(&self) -> bool {
        self.embedding_shape.len() >= 3 && self.embedding_shape.iter().any(|&d| d < 0)
    }

    /// Runs the head on pairs of embeddings; returns the raw outputs per pair. One head run
    /// for the lot, except for maps of any size: one run per stretch of pairs whose maps have
    /// the same sizes, at most [`HEAD_SIMILARITY_BUDGET`] similarities each.
    pub fn head_raw(&self, pairs: &[(&Embedding, &Embedding)]) -> Result<Vec<RawPose>, ModelError> {
        if !self.takes_maps_of_any_size() {
            return self.head_run(pairs);
        }
        let mut out = Vec::with_capacity(pairs.len());
        for run in map_head_runs(pairs, HEAD_SIMILARITY_BUDGET) {
            out.extend(self.head_run(&pairs[run])?);
        }
        Ok(out)
    }

    /// One head run on pairs whose embeddings a (and b) all have the same shape.
    fn head_run(&self, pairs: &[(&Embedding, &Embedding)]) -> Result<Vec<RawPose>, ModelError> {
        let Some(&(first_a, first_b)) = pairs.first() else { return Ok(Vec::new()) };
        let maps = self.takes_maps_of_any_size();
        for e in [first_a, first_b] {
            let len = e.values.len();
            if let Some(expected) = self.embedding_len()
                && expected != len
            {
                return Err(ModelError::EmbeddingSize { expected, got: len });
            }
            let fits = e.shape.len() == self.embedding_shape.len()
                && e.shape.iter().zip(&self.embedding_shape).all(|(&g, &d)| d < 0 || g as i64 == d);
            if maps && !fits {
                return Err(ModelError::EmbeddingShape {
                    expected: dims_text(&self.embedding_shape),
                    got: dims_text(&e.shape.iter().map(|&d| d as i64).collect::<Vec<_>>()),
                });
            }
        }
        let n = pairs.len();
        let mut a = Vec::with_capacity(n * first_a.values.len());
        let mut b = Vec::with_capacity(n * first_b.values.len());
        for (ea, eb) in pairs {
            for (e, first) in [(ea, first_a), (eb, first_b)] {
                // maps: each side keeps its first map's shape; vectors: one length for all
                let same = if maps {
                    e.shape == first.shape
                } else {
                    e.values.len() == first_a.values.len()
                };
                if !same {
                    let expected = if maps { first } else { first_a }.values.len();
                    return Err(ModelError::EmbeddingSize { expected, got: e.values.len() });
                }
            }
            a.extend_from_slice(&ea.values);
            b.extend_from_slice(&eb.values);
        }
        let make = |data: Vec<f32>, first: &Embedding| {
            let shape = if maps {
                std::iter::once(n as i64).chain(first.shape.iter().map(|&d| d as i64)).collect()
            } else {
                self.head_input_shape(n, first_a.values.len())
            };
            Tensor::from_array((shape, data)).map_err(|source| OnnxError::Runtime {
                context: "building the head input".into(),
                source,
            })
        };
        let (ta, tb) = (make(a, first_a)?, make(b, first_b)?);
        let mut session = self.head.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let outputs = session
            .run(ort::inputs!["embedding_a" => ta, "embedding_b" => tb])
            .map_err(|source| OnnxError::Runtime { context: "running the head".into(), source })?;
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

/// The head runs for pairs of maps of any size: stretches of consecutive pairs whose maps a
/// (and b) have one shape, each of at most `budget` `pairs x positions of a x positions of b`
/// (at least one pair).
fn map_head_runs(pairs: &[(&Embedding, &Embedding)], budget: usize) -> Vec<std::ops::Range<usize>> {
    let cells = |e: &Embedding| e.shape.iter().skip(1).product::<usize>().max(1);
    let mut runs = Vec::new();
    let mut start = 0;
    while start < pairs.len() {
        let (a0, b0) = pairs[start];
        let most = (budget / cells(a0).saturating_mul(cells(b0))).max(1);
        let mut end = start + 1;
        while end < pairs.len()
            && end - start < most
            && pairs[end].0.shape == a0.shape
            && pairs[end].1.shape == b0.shape
        {
            end += 1;
        }
        runs.push(start..end);
        start = end;
    }
    runs
}

/// A normalised head output, or why it could not be normalised.
pub type PoseResult = Result<RelativePose, GeometryError>;

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
