//! Running a model over a pair list into estimate records (what `relpose infer --pairs` and
//! `relpose eval` do), with the Siamese cache: each distinct image path is encoded once.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::model::{ImageFailure, Model, ModelError, PairOutcome, Progress, RunStats};
use crate::records::{EstimateRecord, PairRecord};

/// Why a pair list could not be run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EstimateError {
    /// A pair has no image path (a rig without images, or a hand-written list).
    #[error("pair {pair} has no {side} (null image path)")]
    NoImage {
        /// The pair's position in the list.
        pair: usize,
        /// `image_a` or `image_b`.
        side: &'static str,
    },
    /// The list is empty.
    #[error("the pair list is empty")]
    Empty,
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// How a pair list is run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PairListOptions {
    /// The method name written into the records, e.g. `cnn:default`.
    pub method: String,
    /// Folder that relative image paths are relative to.
    pub images_dir: PathBuf,
    /// Skip unreadable images (their pairs are recorded as failed) instead of stopping.
    pub keep_going: bool,
    /// Use the Siamese cache (the default). `false` encodes both images of every pair anew,
    /// for benchmarks; it stops at the first unreadable image whatever `keep_going` says.
    pub cache: bool,
}

/// A run over a pair list.
#[derive(Debug)]
pub struct PairListRun {
    /// One record per pair, in list order.
    pub records: Vec<EstimateRecord>,
    /// Images skipped with `keep_going`.
    pub image_failures: Vec<ImageFailure>,
    /// Pairs skipped with `keep_going` because an image path is null (their positions).
    pub pairs_without_images: Vec<usize>,
    /// Counts and timings of the model run.
    pub stats: RunStats,
}

/// The uncached run: every pair encodes both its images.
fn naive_run(
    model: &Model,
    images: &[PathBuf],
    jobs: &[(usize, usize)],
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<crate::model::PairRun, ModelError> {
    let started = std::time::Instant::now();
    let mut estimates = Vec::with_capacity(jobs.len());
    for (k, job) in jobs.chunks(1).enumerate() {
        let poses = model.estimate_pairs_naive(images, job)?;
        estimates.extend(poses.into_iter().map(PairOutcome::Estimated));
        progress(Progress { done: k + 1, total: jobs.len() });
    }
    let stats = RunStats {
        images_encoded: 2 * jobs.len(),
        encoder_runs: jobs.len(),
        head_runs: jobs.len(),
        total_s: started.elapsed().as_secs_f64(),
        ..RunStats::default()
    };
    Ok(crate::model::PairRun { estimates, image_failures: Vec::new(), stats })
}

/// Resolves an image path of a pair list against `images_dir`.
pub fn resolve_image(images_dir: &Path, image: &str) -> PathBuf {
    let p = Path::new(image);
    if p.is_absolute() { p.to_path_buf() } else { images_dir.join(p) }
}

/// Runs `model` on every pair of `pairs`. `time_ms` of each record is the run's wall time
/// divided by the number of pairs (the cache shares encoder work between pairs).
pub fn run_pair_list(
    model: &Model,
    pairs: &[PairRecord],
    options: &PairListOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PairListRun, EstimateError> {
    if pairs.is_empty() {
        return Err(EstimateError::Empty);
    }
    let mut images: Vec<PathBuf> = Vec::new();
    let mut index_of: HashMap<PathBuf, usize> = HashMap::new();
    let mut jobs: Vec<(usize, usize)> = Vec::new();
    let mut job_of_pair: Vec<Option<usize>> = Vec::with_capacity(pairs.len());
    let mut pairs_without_images = Vec::new();
    for (i, pair) in pairs.iter().enumerate() {
        let (a, b) = match (&pair.image_a, &pair.image_b) {
            (Some(a), Some(b)) => (a, b),
            (a, _) => {
                if options.keep_going {
                    pairs_without_images.push(i);
                    job_of_pair.push(None);
                    continue;
                }
                return Err(EstimateError::NoImage {
                    pair: i,
                    side: if a.is_none() { "image_a" } else { "image_b" },
                });
            }
        };
        let mut index = |image: &str| {
            let path = resolve_image(&options.images_dir, image);
            *index_of.entry(path.clone()).or_insert_with(|| {
                images.push(path);
                images.len() - 1
            })
        };
        let (ia, ib) = (index(a), index(b));
        job_of_pair.push(Some(jobs.len()));
        jobs.push((ia, ib));
    }
    let run = if options.cache {
        model.estimate_pairs(&images, &jobs, options.keep_going, progress)?
    } else {
        naive_run(model, &images, &jobs, progress)?
    };
    let per_pair_ms = run.stats.total_s * 1e3 / pairs.len() as f64;
    let records = pairs
        .iter()
        .zip(&job_of_pair)
        .map(|(pair, job)| {
            let pose = job.and_then(|j| match &run.estimates[j] {
                PairOutcome::Estimated(p) => Some(p),
                PairOutcome::Failed(_) => None,
            });
            EstimateRecord::new(&options.method, pair, pose, per_pair_ms)
        })
        .collect();
    Ok(PairListRun {
        records,
        image_failures: run.image_failures,
        pairs_without_images,
        stats: run.stats,
    })
}
