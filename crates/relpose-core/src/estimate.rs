//! Estimating relative poses: the [`Estimator`] every front end calls ([`estimator`]), and
//! the CNN's pair-list runner with the Siamese cache (each distinct image path encoded once).
//! [`two_stage`] runs the `features` and `two-stage` methods, [`intrinsics`] finds the
//! images' intrinsics for them, [`single`] runs images in memory.

pub mod confidence;
pub mod confidence_fit;
pub mod correspondences;
pub mod estimator;
pub mod feature_cache;
pub mod intrinsics;
pub mod method;
pub mod single;
pub mod two_stage;

pub use correspondences::{Correspondences, Estimate};
pub use estimator::{Estimator, EstimatorConfig};

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use image::RgbImage;

use crate::model::{
    ImageFailure, ImageSource, Model, ModelError, PairFailure, PairOptions, PairOutcome, Progress,
    RunStats,
};
use crate::preprocess::PreprocessError;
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
    /// Features of an image could not be computed.
    #[error("{image}: {source}")]
    Features {
        /// The image.
        image: String,
        /// What went wrong.
        #[source]
        source: Box<crate::features::FeatureError>,
    },
    /// Features could not be matched (an invalid matcher option).
    #[error("matching features: {source}")]
    Matching {
        /// What went wrong.
        #[source]
        source: Box<crate::features::FeatureError>,
    },
    /// A network of the method (XFeat, LighterGlue) could not be loaded.
    #[error("loading {what}: {source}")]
    Network {
        /// The network.
        what: &'static str,
        /// What went wrong.
        #[source]
        source: Box<crate::features::FeatureError>,
    },
    /// A method was run without a model it needs.
    #[error("this method needs {what}, which was not loaded")]
    MissingModel {
        /// The model.
        what: &'static str,
    },
    /// A pair's intrinsics were invalid or for another image size.
    #[error(transparent)]
    Intrinsics(#[from] intrinsics::IntrinsicsError),
    /// The run was cancelled (its [`Cancel`] was set); nothing was returned.
    #[error("cancelled")]
    Cancelled,
}

/// A cancellation flag shared with whoever may stop a run (a Ctrl-C handler): once set, the
/// run stops before its next batch of images or pair and returns [`EstimateError::Cancelled`].
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A flag that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag shared with `flag` (as a signal handler registers it).
    pub fn from_flag(flag: Arc<AtomicBool>) -> Self {
        Self(flag)
    }

    /// Sets the flag.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether the flag is set.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

impl PartialEq for Cancel {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Eq for Cancel {}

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
    /// for benchmarks.
    pub cache: bool,
    /// Stops the run early when set.
    pub cancel: Cancel,
}

/// An image path that reads as an error once the run is cancelled, so that the cached run
/// stops before its next batch of images.
struct Cancellable<'a> {
    path: &'a PathBuf,
    cancel: &'a Cancel,
}

impl ImageSource for Cancellable<'_> {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        if self.cancel.is_cancelled() {
            return Err(PreprocessError::Read {
                path: self.path.clone(),
                source: std::io::Error::from(std::io::ErrorKind::Interrupted),
            });
        }
        self.path.load()
    }

    fn label(&self) -> String {
        self.path.label()
    }

    fn path(&self) -> Option<&Path> {
        Some(self.path)
    }
}

/// A pair of a run without an estimate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FailedPair {
    /// Its position in the pair list.
    pub pair: usize,
    /// Why: the image error, `no image path`, the intrinsics error, a degenerate model
    /// output, or the method's `no pose: ...`.
    pub reason: String,
    /// Whether an input error failed it (an unreadable image, no image path, rejected
    /// intrinsics, a degenerate output), as opposed to the method finding no pose.
    pub error: bool,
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
    /// Every pair without an estimate, and why, in list order.
    pub failed_pairs: Vec<FailedPair>,
    /// Counts and timings of the model run.
    pub stats: RunStats,
    /// Asked for ([`estimator::Estimator::run_pair_list_with_matches`]): per pair, the matches
    /// a pose from matches was solved on (`None` for the CNN's pose and failures); otherwise
    /// empty.
    pub correspondences: Vec<Option<correspondences::Correspondences>>,
}

/// The uncached run: every pair encodes both its images. With `keep_going` an unreadable
/// image fails the pairs that use it; a degenerate output fails its pair as in the cached run.
fn naive_run(
    model: &Model,
    images: &[PathBuf],
    jobs: &[(usize, usize)],
    options: &PairListOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<crate::model::PairRun, EstimateError> {
    let started = std::time::Instant::now();
    let mut estimates = Vec::with_capacity(jobs.len());
    let mut image_failures: Vec<ImageFailure> = Vec::new();
    let mut encoded = 0;
    for (k, &(a, b)) in jobs.iter().enumerate() {
        if options.cancel.is_cancelled() {
            return Err(EstimateError::Cancelled);
        }
        if let Some(failed) =
            [a, b].into_iter().find(|i| image_failures.iter().any(|f| f.index == *i))
        {
            estimates.push(PairOutcome::Failed(PairFailure::Image { index: failed }));
        } else {
            match model.estimate_pairs_naive(images, &[(a, b)]) {
                Ok(poses) => {
                    encoded += 2;
                    estimates.extend(poses.into_iter().map(PairOutcome::Estimated));
                }
                Err(ModelError::Degenerate { source, .. }) => {
                    encoded += 2;
                    estimates.push(PairOutcome::Failed(PairFailure::Degenerate(source)));
                }
                Err(ModelError::Image { label, source }) if options.keep_going => {
                    let index = if label == images[a].label() { a } else { b };
                    image_failures.push(ImageFailure { index, label, error: source });
                    estimates.push(PairOutcome::Failed(PairFailure::Image { index }));
                }
                Err(e) => return Err(e.into()),
            }
        }
        progress(Progress { done: k + 1, total: jobs.len() });
    }
    let stats = RunStats {
        images_encoded: encoded,
        encoder_runs: encoded / 2,
        head_runs: encoded / 2,
        total_s: started.elapsed().as_secs_f64(),
        ..RunStats::default()
    };
    Ok(crate::model::PairRun { estimates, image_failures, stats })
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
        let sources: Vec<Cancellable<'_>> =
            images.iter().map(|path| Cancellable { path, cancel: &options.cancel }).collect();
        let run = model.estimate_pairs(
            &sources,
            &jobs,
            &PairOptions::default().with_keep_going(options.keep_going),
            progress,
        );
        if options.cancel.is_cancelled() {
            return Err(EstimateError::Cancelled);
        }
        run?
    } else {
        naive_run(model, &images, &jobs, options, progress)?
    };
    let per_pair_ms = run.stats.total_s * 1e3 / pairs.len() as f64;
    let mut failed_pairs = Vec::new();
    let records = pairs
        .iter()
        .zip(&job_of_pair)
        .enumerate()
        .map(|(i, (pair, job))| {
            let outcome = job.map(|j| &run.estimates[j]);
            let reason = match outcome {
                None => Some("no image path".to_owned()),
                Some(PairOutcome::Estimated(_)) => None,
                Some(PairOutcome::Failed(PairFailure::Image { index })) => {
                    Some(run.image_failures.iter().find(|f| f.index == *index).map_or_else(
                        || format!("{}: unreadable", images[*index].display()),
                        |f| f.error.to_string(),
                    ))
                }
                Some(PairOutcome::Failed(PairFailure::Degenerate(e))) => {
                    Some(format!("degenerate model output: {e}"))
                }
                Some(PairOutcome::Failed(_)) => Some("not estimated".to_owned()),
            };
            if let Some(reason) = reason {
                failed_pairs.push(FailedPair { pair: i, reason, error: true });
            }
            let pose = match outcome {
                Some(PairOutcome::Estimated(p)) => Some(p),
                _ => None,
            };
            EstimateRecord::new(&options.method, pair, pose, per_pair_ms)
        })
        .collect();
    Ok(PairListRun {
        records,
        image_failures: run.image_failures,
        pairs_without_images,
        failed_pairs,
        stats: run.stats,
        correspondences: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelOptions;

    fn tiny() -> Model {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/tiny_model");
        Model::load(&dir, &ModelOptions::default().with_threads(1).with_batch_size(2)).unwrap()
    }

    /// `n` images in `dir` (the last one unreadable when `broken`) and all their pairs.
    fn list(dir: &Path, n: usize, broken: bool) -> Vec<PairRecord> {
        for k in 0..n {
            let path = dir.join(format!("{k}.png"));
            if broken && k == n - 1 {
                std::fs::write(&path, b"not a png").unwrap();
            } else {
                RgbImage::from_fn(70 + 9 * k as u32, 50, |x, y| {
                    image::Rgb([(x * 7 % 256) as u8, ((y + 30 * k as u32) % 256) as u8, 90])
                })
                .save(&path)
                .unwrap();
            }
        }
        let mut pairs = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                pairs.push(PairRecord {
                    image_a: Some(format!("{a}.png")),
                    image_b: Some(format!("{b}.png")),
                    ..PairRecord::default()
                });
            }
        }
        pairs
    }

    fn options(dir: &Path, keep_going: bool, cache: bool) -> PairListOptions {
        PairListOptions {
            method: "cnn:tiny".into(),
            images_dir: dir.to_path_buf(),
            keep_going,
            cache,
            cancel: Cancel::new(),
        }
    }

    #[test]
    fn keep_going_works_without_the_cache_too() {
        let m = tiny();
        let dir = tempfile::tempdir().unwrap();
        let pairs = list(dir.path(), 4, true);
        let failed =
            |run: &PairListRun| -> Vec<bool> { run.records.iter().map(|r| r.failed).collect() };
        let cached = run_pair_list(&m, &pairs, &options(dir.path(), true, true), &|_| {}).unwrap();
        let naive = run_pair_list(&m, &pairs, &options(dir.path(), true, false), &|_| {}).unwrap();
        // Pairs (0,3), (1,3), (2,3) use the broken image 3.
        assert_eq!(failed(&cached), [false, false, true, false, true, true]);
        assert_eq!(failed(&naive), failed(&cached));
        assert_eq!(naive.image_failures.len(), 1);
        assert!(naive.image_failures[0].label.ends_with("3.png"));
        for (n, c) in naive.records.iter().zip(&cached.records) {
            match (n.q, c.q) {
                (Some(a), Some(b)) => assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)),
                (a, b) => assert_eq!(a, b),
            }
        }
        // Without keep_going both stop at the broken image.
        for cache in [true, false] {
            let err =
                run_pair_list(&m, &pairs, &options(dir.path(), false, cache), &|_| {}).unwrap_err();
            assert!(err.to_string().contains("3.png"), "{err}");
        }
    }

    #[test]
    fn a_cancelled_run_stops_at_the_next_batch() {
        let m = tiny();
        let dir = tempfile::tempdir().unwrap();
        let pairs = list(dir.path(), 6, false);
        for (cache, keep_going) in [(true, false), (true, true), (false, false), (false, true)] {
            let opts = options(dir.path(), keep_going, cache);
            let steps = std::sync::Mutex::new(Vec::new());
            // Cancel after the first progress report (first batch of images, or first pair).
            let err = run_pair_list(&m, &pairs, &opts, &|p| {
                steps.lock().unwrap().push(p.done);
                opts.cancel.cancel();
            })
            .unwrap_err();
            assert!(matches!(err, EstimateError::Cancelled), "{err}");
            let steps = steps.into_inner().unwrap();
            // It stops at once; only the cached run with keep_going still reports its remaining
            // (now failing, so not encoded) batches.
            if !(cache && keep_going) {
                assert_eq!(steps.len(), 1, "cache {cache}, keep_going {keep_going}: {steps:?}");
            }
        }
        // A flag set before the run stops it before any work.
        let opts = options(dir.path(), false, true);
        opts.cancel.cancel();
        let err =
            run_pair_list(&m, &pairs, &opts, &|_| panic!("no progress expected")).unwrap_err();
        assert!(matches!(err, EstimateError::Cancelled));
    }
}
