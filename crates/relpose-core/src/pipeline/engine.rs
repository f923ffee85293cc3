//! The engine every entry point runs, whatever the method: the pairs `jobs` over a set of
//! images (`estimate_jobs`). The CNN's poses come from the Siamese cache (each distinct
//! image encoded once) or, without it, from both images of every pair encoded anew; XFeat's
//! features from the feature cache (each distinct image detected once, in stretches of
//! consecutive pairs that bound its memory); then each pair is solved on every core. Two
//! images ([`super::images`]), image batches and pair lists ([`super::pair_list`]) only say
//! what the jobs are and turn their outcomes into estimates.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::time::Instant;

use super::confidence::cnn_method_confidence;
use super::config::{Matcher, Method, MethodOptions, Networks};
use super::feature_cache::{FeatureCache, estimate_cached};
use super::two_stage::PairEstimate;
use super::{Estimate, EstimateError};
use crate::model::{CacheOptions, Model, ModelError, PairFailure, PairOutcome, PairRun, RunStats};
use crate::pose::RelativePose;
use crate::records::{EstimateRecord, PairRecord};
use crate::source::{Cancel, ImageFailure, ImageSource, Progress};

/// How a run goes: what an unreadable image does, whether the CNN uses its cache, and the
/// flag that stops the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunControl {
    /// An image that cannot be read fails only the pairs that use it instead of stopping
    /// the run.
    pub keep_going: bool,
    /// Encode each distinct image once (the default). `false` encodes both images of every
    /// pair anew, for benchmarks.
    pub cache: bool,
    /// Stops the run before its next batch of images or pair when set.
    pub cancel: Cancel,
}

impl Default for RunControl {
    fn default() -> Self {
        Self { keep_going: false, cache: true, cancel: Cancel::new() }
    }
}

/// The pose the engine found for a job: the CNN's (`--method cnn`) or the estimate of
/// `features` and `two-stage` (which may have no pose: the method found none).
#[derive(Debug)]
pub(crate) enum Found {
    /// The CNN's pose.
    Cnn(RelativePose),
    /// The estimate of `features` or `two-stage`.
    Pair(Box<PairEstimate>),
}

impl Found {
    /// The estimate of the job whose pair is `pair`: its record, and the matches of a pose
    /// from matches.
    pub(crate) fn into_estimate(self, method: &str, pair: &PairRecord, time_ms: f64) -> Estimate {
        match self {
            Self::Cnn(pose) => Estimate {
                pose: Some(pose),
                record: EstimateRecord {
                    confidence: Some(cnn_method_confidence()),
                    ..EstimateRecord::new(method, pair, Some(&pose), time_ms)
                },
                correspondences: None,
            },
            Self::Pair(e) => e.into_estimate(method, pair, time_ms),
        }
    }
}

/// Why a job has no estimate: the reason (for the failed-pairs report), the error where
/// there is one, and whether it stops a run without `keep_going` (the job's own error, such
/// as rejected intrinsics; not an image skipped under `keep_going`, whose job has no error,
/// nor the CNN's degenerate output, which fails its pair only).
#[derive(Debug)]
pub(crate) struct JobFailure {
    /// What went wrong, in words.
    pub reason: String,
    /// The error, where there is one.
    pub error: Option<EstimateError>,
    /// Whether the error stops a run without `keep_going`.
    pub stops: bool,
}

impl JobFailure {
    /// A failure that stops a run without `keep_going` when it has an error.
    pub(crate) fn new(reason: String, error: Option<EstimateError>) -> Box<Self> {
        let stops = error.is_some();
        Box::new(Self { reason, error, stops })
    }

    /// The error of a job asked for alone.
    pub(crate) fn into_error(self) -> EstimateError {
        self.error.unwrap_or(EstimateError::NotEstimated { reason: self.reason })
    }
}

/// The outcome of one job.
pub(crate) type JobOutcome = Result<Found, Box<JobFailure>>;

/// What [`estimate_jobs`] returns.
#[derive(Debug)]
pub(crate) struct JobsRun {
    /// One outcome per job, in order (a job without images: "no image path").
    pub outcomes: Vec<JobOutcome>,
    /// Images the CNN could not read under `keep_going`.
    pub image_failures: Vec<ImageFailure>,
    /// Counts and timings (the CNN's counts; the whole run's time).
    pub stats: RunStats,
}

/// The CNN's pose of each pair of `jobs` (positions in `images`), with the cache or without.
fn run_cnn<S: ImageSource>(
    model: &Model,
    images: &[S],
    jobs: &[(usize, usize)],
    control: &RunControl,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PairRun, EstimateError> {
    let run = if control.cache {
        let report = |p: Progress| {
            progress(p);
            if control.cancel.is_cancelled() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        };
        model
            .estimate_pairs_until(
                images,
                jobs,
                &CacheOptions { keep_going: control.keep_going },
                &report,
            )
            .map_err(|e| match e {
                ModelError::Interrupted { .. } => EstimateError::Cancelled,
                other => other.into(),
            })?
    } else {
        naive_run(model, images, jobs, control, progress)?
    };
    if control.cancel.is_cancelled() {
        return Err(EstimateError::Cancelled);
    }
    Ok(run)
}

/// The uncached run: every pair encodes both its images. With `keep_going` an unreadable
/// image fails the pairs that use it; a degenerate output fails its pair as in the cached run.
fn naive_run<S: ImageSource>(
    model: &Model,
    images: &[S],
    jobs: &[(usize, usize)],
    control: &RunControl,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PairRun, EstimateError> {
    let started = Instant::now();
    let mut estimates = Vec::with_capacity(jobs.len());
    let mut image_failures: Vec<ImageFailure> = Vec::new();
    let mut encoded = 0;
    for (k, &(a, b)) in jobs.iter().enumerate() {
        if control.cancel.is_cancelled() {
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
                Err(ModelError::Image { label, source }) if control.keep_going => {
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
    Ok(PairRun { estimates, image_failures, stats })
}

/// Why the CNN has no pose for pair `pair` of the run, as a job failure that never stops the
/// run (an unreadable image stops it before, without `keep_going`).
fn cnn_failure(
    failure: &PairFailure,
    pair: usize,
    run: &PairRun,
    images: &[impl ImageSource],
) -> Box<JobFailure> {
    let (reason, error) = match failure {
        PairFailure::Image { index } => {
            let reason = run.image_failures.iter().find(|f| f.index == *index).map_or_else(
                || format!("{}: unreadable", images[*index].label()),
                |f| f.error.to_string(),
            );
            (reason, None)
        }
        PairFailure::Degenerate(e) => (
            format!("degenerate model output: {e}"),
            Some(ModelError::Degenerate { pair, source: e.clone() }.into()),
        ),
        PairFailure::Pending => ("not estimated".to_owned(), None),
    };
    Box::new(JobFailure { reason, error, stops: false })
}

/// Runs of consecutive jobs such that no run uses more than `max_images` distinct images (at
/// least 2): the feature cache of a long pair list is held one run at a time.
fn feature_runs(jobs: &[Option<(usize, usize)>], max_images: usize) -> Vec<std::ops::Range<usize>> {
    let max_images = max_images.max(2);
    let mut runs = Vec::new();
    let mut start = 0;
    let mut seen = std::collections::HashSet::new();
    for (i, job) in jobs.iter().enumerate() {
        let Some((a, b)) = *job else { continue };
        let new = usize::from(!seen.contains(&a)) + usize::from(a != b && !seen.contains(&b));
        if seen.len() + new > max_images {
            runs.push(start..i);
            start = i;
            seen.clear();
        }
        seen.insert(a);
        seen.insert(b);
    }
    if start < jobs.len() || runs.is_empty() {
        runs.push(start..jobs.len());
    }
    runs
}

/// Estimates the pairs `jobs` (positions in `images`; `None` for a pair without images) by
/// `method` with the networks `nets`, `pairs` holding each job's pair record (its names and
/// K). Every network the method needs must be given. Without `keep_going`, an unreadable
/// image, rejected intrinsics or a failed detection is the error; with it, the job fails.
/// `progress` is called as images and pairs are done; a set cancel flag stops the run
/// ([`EstimateError::Cancelled`]).
pub(crate) fn estimate_jobs<S: ImageSource>(
    nets: Networks<'_>,
    method: &MethodOptions,
    images: &[S],
    jobs: &[Option<(usize, usize)>],
    pairs: &[PairRecord],
    control: &RunControl,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<JobsRun, EstimateError> {
    let started = Instant::now();
    for (i, &(a, b)) in jobs.iter().enumerate().filter_map(|(i, j)| Some((i, j.as_ref()?))) {
        if let Some(index) = [a, b].into_iter().find(|&k| k >= images.len()) {
            return Err(ModelError::PairIndex { pair: i, index, count: images.len() }.into());
        }
    }
    let needs_cnn = method.method != Method::Features;
    let cnn_model =
        needs_cnn.then(|| nets.cnn.ok_or(EstimateError::MissingModel { what: "the CNN" }));
    let cnn_model = cnn_model.transpose()?;
    let xfeat = if method.method == Method::Cnn {
        None
    } else {
        if method.two_stage.matcher == Matcher::LighterGlue && nets.glue.is_none() {
            return Err(EstimateError::MissingModel { what: "LighterGlue" });
        }
        method
            .two_stage
            .check()
            .map_err(|source| EstimateError::Matching { source: Box::new(source) })?;
        Some(nets.xfeat.ok_or(EstimateError::MissingModel { what: "XFeat" })?)
    };
    if control.cancel.is_cancelled() {
        return Err(EstimateError::Cancelled);
    }
    // the jobs with images, and each job's position among them
    let compact: Vec<(usize, usize)> = jobs.iter().flatten().copied().collect();
    let mut next = 0..;
    let position: Vec<Option<usize>> = jobs.iter().map(|j| j.and_then(|_| next.next())).collect();
    let cnn_run = match cnn_model {
        Some(model) => Some(run_cnn(model, images, &compact, control, progress)?),
        None => None,
    };
    let no_images = || Err(JobFailure::new("no image path".to_owned(), None));
    let Some(xfeat) = xfeat else {
        // the CNN alone
        let run = cnn_run.ok_or(EstimateError::MissingModel { what: "the CNN" })?;
        let outcomes = position
            .iter()
            .map(|p| match p.map(|p| (p, &run.estimates[p])) {
                None => no_images(),
                Some((_, PairOutcome::Estimated(pose))) => Ok(Found::Cnn(*pose)),
                Some((p, PairOutcome::Failed(f))) => Err(cnn_failure(f, p, &run, images)),
            })
            .collect();
        let stats = RunStats { total_s: started.elapsed().as_secs_f64(), ..run.stats };
        return Ok(JobsRun { outcomes, image_failures: run.image_failures, stats });
    };
    let cnn_pose = |job: usize| -> Option<RelativePose> {
        cnn_run.as_ref()?.estimates[position[job]?].pose().copied()
    };
    let keep_small = method.method == Method::TwoStage;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let mut outcomes: Vec<JobOutcome> = Vec::with_capacity(jobs.len());
    // The features of at most `cached_images` images are held at once: runs of consecutive
    // jobs, each run's images detected before its pairs are matched (an image that two runs
    // share is detected twice).
    for run in feature_runs(jobs, method.two_stage.cached_images()) {
        let mut used: Vec<usize> =
            jobs[run.clone()].iter().flatten().flat_map(|&(a, b)| [a, b]).collect();
        used.sort_unstable();
        used.dedup();
        let local: HashMap<usize, usize> = used.iter().enumerate().map(|(l, &g)| (g, l)).collect();
        let sources: Vec<&S> = used.iter().map(|&g| &images[g]).collect();
        let cache = FeatureCache::compute(xfeat, &sources, control, keep_small, progress)?;
        // the run's jobs with images, as positions in its cache
        let run_jobs: Vec<usize> = run.clone().filter(|&i| jobs[i].is_some()).collect();
        let local_jobs: Vec<(usize, usize)> =
            run_jobs.iter().filter_map(|&i| jobs[i].map(|(a, b)| (local[&a], local[&b]))).collect();
        let tick = || {
            let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            progress(Progress { done: n, total: jobs.len() });
        };
        let mut estimated = estimate_cached(
            &cache,
            &sources,
            &local_jobs,
            &|j| &pairs[run_jobs[j]],
            &|j| cnn_pose(run_jobs[j]),
            method,
            nets.glue,
            &control.cancel,
            &tick,
        )
        .into_iter();
        for i in run {
            outcomes.push(match (jobs[i], estimated.next()) {
                (None, _) => no_images(),
                (Some(_), Some(outcome)) => outcome.map(|e| Found::Pair(Box::new(e))),
                (Some(_), None) => Err(JobFailure::new("not estimated".to_owned(), None)),
            });
        }
    }
    if control.cancel.is_cancelled() {
        return Err(EstimateError::Cancelled);
    }
    let image_failures = cnn_run.map(|r| r.image_failures).unwrap_or_default();
    let stats = RunStats { total_s: started.elapsed().as_secs_f64(), ..RunStats::default() };
    Ok(JobsRun { outcomes, image_failures, stats })
}

#[cfg(test)]
mod tests {
    use super::super::config::TwoStageOptions;
    use super::*;

    #[test]
    fn feature_runs_hold_at_most_so_many_images() {
        let jobs = [Some((0, 1)), Some((1, 2)), None, Some((2, 3)), Some((0, 3)), Some((3, 3))];
        assert_eq!(feature_runs(&jobs, 100), vec![0..6]);
        assert_eq!(feature_runs(&jobs, 3), vec![0..3, 3..6]);
        assert_eq!(feature_runs(&jobs, 2), vec![0..1, 1..3, 3..4, 4..6]);
        assert_eq!(feature_runs(&[None, None], 2), vec![0..2]);
        assert_eq!(feature_runs(&[], 2), vec![0..0]);
        let opts = TwoStageOptions::default();
        assert_eq!(opts.cached_images(), (4usize << 30) / (4096 * 268));
        assert_eq!(TwoStageOptions { feature_cache_bytes: 0, ..opts }.cached_images(), 2);
    }
}
