//! The Siamese cache: [`Model::estimate_pairs`] decodes and encodes every image referred to by
//! a pair once, in batches, then runs the head on the pairs in batches; the types of its
//! results ([`PairRun`], [`PairOutcome`], [`RunStats`]).

use std::ops::ControlFlow;
use std::time::Instant;

use rayon::prelude::*;

use crate::camera::ImageSize;
use crate::pose::{GeometryError, RelativePose};
use crate::preprocess::{self, ChwImage, PreprocessError};
use crate::source::{ImageFailure, ImageSource, Progress};

use super::{Embedding, Model, ModelError};
use crate::onnx::OnnxError;

/// How [`Model::estimate_pairs`] runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheOptions {
    /// An image that cannot be read fails only the pairs that use it (reported in
    /// [`PairRun::image_failures`]) instead of stopping the run.
    pub keep_going: bool,
}

impl CacheOptions {
    /// These options with `keep_going` set (see [`CacheOptions::keep_going`]).
    pub fn with_keep_going(mut self, keep_going: bool) -> Self {
        self.keep_going = keep_going;
        self
    }
}

impl Model {
    /// Estimates many pairs over a set of images with the Siamese cache: every image referred
    /// to by a pair is decoded (in parallel) and encoded once, in batches; then the head runs
    /// on the pairs in batches. `pairs` holds indices into `images`.
    ///
    /// With [`CacheOptions::keep_going`], an image that cannot be read fails only the pairs
    /// that use it (they are reported in [`PairRun::image_failures`]); otherwise the first
    /// such image stops the run with [`ModelError::Image`].
    pub fn estimate_pairs<S: ImageSource>(
        &self,
        images: &[S],
        pairs: &[(usize, usize)],
        options: &CacheOptions,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PairRun, ModelError> {
        self.estimate_pairs_until(images, pairs, options, &|p| {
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
        options: &CacheOptions,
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
                    Err(source) if options.keep_going => failures.push(ImageFailure {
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
            let chws: Vec<&ChwImage> = ok.iter().map(|(_, chw)| chw).collect();
            let (encoded, runs) = self.encode_by_size(&chws)?;
            stats.encoder_runs += runs;
            stats.images_encoded += encoded.len();
            for ((i, _), e) in ok.iter().zip(encoded) {
                embeddings[*i] = Some(e);
            }
            stats.encode_s += t1.elapsed().as_secs_f64();
            done += chunk.len();
            if progress(Progress { done, total: total_steps }).is_break() {
                return Err(ModelError::Interrupted { done, total: total_steps });
            }
        }
        let t2 = Instant::now();
        let mut estimates: Vec<PairOutcome> = Vec::with_capacity(pairs.len());
        let head_batch = self.head_batch_size();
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

    /// Encodes prepared images of possibly different sizes: one encoder run per size (a
    /// fixed-size model gives one; a `dynamic` one may give more). Returns the embeddings in
    /// the order of `images` and the number of encoder runs.
    fn encode_by_size(&self, images: &[&ChwImage]) -> Result<(Vec<Embedding>, usize), ModelError> {
        let mut groups: Vec<(ImageSize, Vec<usize>)> = Vec::new();
        for (k, chw) in images.iter().enumerate() {
            match groups.iter_mut().find(|(s, _)| *s == chw.size) {
                Some((_, members)) => members.push(k),
                None => groups.push((chw.size, vec![k])),
            }
        }
        let mut out: Vec<Option<Embedding>> = vec![None; images.len()];
        for (_, members) in &groups {
            let batch: Vec<&ChwImage> = members.iter().map(|&k| images[k]).collect();
            for (&k, e) in members.iter().zip(self.encode(&batch)?) {
                out[k] = Some(e);
            }
        }
        let embeddings = out.into_iter().flatten().collect::<Vec<_>>();
        if embeddings.len() != images.len() {
            return Err(OnnxError::OutputShape {
                file: "encoder",
                name: "embedding",
                got: vec![embeddings.len() as i64],
                expected: format!("[{}, ...]", images.len()),
            }
            .into());
        }
        Ok((embeddings, groups.len()))
    }

    /// The embeddings of `images`, in their order: decoded and prepared in parallel, encoded
    /// in runs of [`Model::batch_size`] images. `progress` is called after every run (`done`
    /// counts images); `ControlFlow::Break` stops with [`ModelError::Interrupted`]. The first
    /// image that cannot be read is an error ([`ModelError::Image`]).
    pub fn embed_images<S: ImageSource>(
        &self,
        images: &[S],
        progress: &(dyn Fn(Progress) -> ControlFlow<()> + Sync),
    ) -> Result<Vec<Embedding>, ModelError> {
        let mut out = Vec::with_capacity(images.len());
        for chunk in images.chunks(self.batch_size) {
            let prepared = chunk
                .par_iter()
                .map(|image| {
                    image
                        .load()
                        .and_then(|img| preprocess::prepare(&img, &self.info.policy))
                        .map_err(|source| ModelError::Image { label: image.label(), source })
                })
                .collect::<Result<Vec<_>, _>>()?;
            out.extend(self.encode_by_size(&prepared.iter().collect::<Vec<_>>())?.0);
            let step = Progress { done: out.len(), total: images.len() };
            if progress(step).is_break() {
                return Err(ModelError::Interrupted { done: step.done, total: step.total });
            }
        }
        Ok(out)
    }

    /// The relative poses of pairs of embeddings, in their order, with the head run on
    /// [`Model::head_batch_size`] pairs at a time. `progress` is called after every run
    /// (`done` counts pairs); `ControlFlow::Break` stops with [`ModelError::Interrupted`]. A
    /// degenerate output is an error naming its pair ([`ModelError::Degenerate`]).
    pub fn estimate_embedded(
        &self,
        pairs: &[(&Embedding, &Embedding)],
        progress: &(dyn Fn(Progress) -> ControlFlow<()> + Sync),
    ) -> Result<Vec<RelativePose>, ModelError> {
        let batch = self.head_batch_size();
        let mut out = Vec::with_capacity(pairs.len());
        for chunk in pairs.chunks(batch) {
            for pose in self.head(chunk)? {
                let pair = out.len();
                out.push(pose.map_err(|source| ModelError::Degenerate { pair, source })?);
            }
            let step = Progress { done: out.len(), total: pairs.len() };
            if progress(step).is_break() {
                return Err(ModelError::Interrupted { done: step.done, total: step.total });
            }
        }
        Ok(out)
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
