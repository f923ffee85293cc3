//! The pair-list engine of `features` and `two-stage` (`relpose infer --pairs`, `relpose
//! eval`): the features of each distinct image computed once ([`FeatureCache`], in runs that
//! bound its memory), the CNN's poses from the Siamese cache, then [`super::two_stage`] per
//! pair, on every core.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use super::intrinsics::{ImageRef, resolve_pair_intrinsics};
use super::method::{Matcher, Method, MethodOptions, Networks};
use super::two_stage::{PairEstimate, estimate_pair};
use super::{
    EstimateError, FailedPair, PairListOptions, PairListRun, resolve_image, run_pair_list,
};
use crate::features::{FeatureError, Features, LighterGlue, XFeat};
use crate::model::{ImageFailure, ImageSource, Progress, RunStats};
use crate::pose::RelativePose;
use crate::records::{EstimateRecord, PairRecord};

/// Whether `e` says an image is below XFeat's 32-pixel cell.
pub fn is_too_small(e: &EstimateError) -> bool {
    matches!(e, EstimateError::Features { source, .. } if matches!(**source, FeatureError::ImageTooSmall { .. }))
}

/// What the feature cache holds for one image.
#[derive(Debug)]
pub enum CachedFeatures {
    /// Its features.
    Ready(Features),
    /// Why it has none (unreadable, or XFeat failed on it): its pairs fail.
    Failed(String),
    /// Too small for XFeat (two-stage gives its pairs the CNN's pose).
    TooSmall,
}

/// Features of each distinct image, computed once (the second cache beside the Siamese one),
/// by the image's position in the list it was computed from.
#[derive(Debug, Default)]
pub struct FeatureCache {
    features: Vec<CachedFeatures>,
    /// Seconds spent decoding and extracting.
    pub total_s: f64,
}

impl FeatureCache {
    /// Computes the features of `images` (each once; give each image once), in parallel
    /// decodes; the network runs are serialised. With `keep_going`, an unreadable image is
    /// remembered as failed; otherwise it is an error. With `keep_small`, an image too small
    /// for XFeat is remembered as such ([`CachedFeatures::TooSmall`]) instead (two-stage
    /// gives its pairs the CNN's pose).
    pub fn compute<S: ImageSource>(
        xfeat: &XFeat,
        images: &[S],
        options: &PairListOptions,
        keep_small: bool,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Self, EstimateError> {
        let started = Instant::now();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let results: Vec<Result<Features, EstimateError>> = images
            .par_iter()
            .map(|source| {
                if options.cancel.is_cancelled() {
                    return Err(EstimateError::Cancelled);
                }
                let image = source.load().map_err(|e| {
                    EstimateError::Model(crate::model::ModelError::Image {
                        label: source.label(),
                        source: e,
                    })
                })?;
                let f = xfeat.detect(&image).map_err(|e| match e {
                    FeatureError::Model(m) => EstimateError::Model(m),
                    other => {
                        EstimateError::Features { image: source.label(), source: Box::new(other) }
                    }
                });
                let k = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                progress(Progress { done: k, total: images.len() });
                f
            })
            .collect();
        if options.cancel.is_cancelled() {
            return Err(EstimateError::Cancelled);
        }
        let mut features = Vec::with_capacity(images.len());
        for r in results {
            features.push(match r {
                Ok(f) => CachedFeatures::Ready(f),
                Err(e) if keep_small && is_too_small(&e) => CachedFeatures::TooSmall,
                Err(e @ (EstimateError::Model(_) | EstimateError::Features { .. }))
                    if options.keep_going =>
                {
                    CachedFeatures::Failed(e.to_string())
                }
                Err(e) => return Err(e),
            });
        }
        Ok(Self { features, total_s: started.elapsed().as_secs_f64() })
    }

    /// What the cache holds for image `i` (`None` past the end of its list).
    pub fn get(&self, i: usize) -> Option<&CachedFeatures> {
        self.features.get(i)
    }
}

/// The estimate of a pair whose features are at hand: its intrinsics (the pair record's
/// `k_a`/`k_b`, then `method.intrinsics`, then the EXIF of the files `paths`; the record's
/// image names are the keys of the intrinsics file), then [`estimate_pair`].
pub(crate) fn estimate_detected_pair(
    pair: &PairRecord,
    (fa, fb): (&Features, &Features),
    (path_a, path_b): (Option<&Path>, Option<&Path>),
    cnn: Option<&RelativePose>,
    method: &MethodOptions,
    glue: Option<&LighterGlue>,
) -> Result<PairEstimate, EstimateError> {
    let (name_a, name_b) =
        (pair.image_a.as_deref().unwrap_or_default(), pair.image_b.as_deref().unwrap_or_default());
    let ia = ImageRef { name: name_a, path: path_a, size: fa.image_size, k: None };
    let ib = ImageRef { name: name_b, path: path_b, size: fb.image_size, k: None };
    let k = resolve_pair_intrinsics(pair, &ia, &ib, &method.intrinsics)?;
    estimate_pair(fa, fb, k.as_ref(), cnn, &method.two_stage, glue)
}

/// Why a pair of [`estimate_cached`] has no estimate: the reason (for the failed-pairs
/// report) and, where the method itself failed on the pair, its error (which stops a run
/// without `keep_going`); `None` where one of its images has no features.
pub(crate) type JobFailure = Box<(String, Option<EstimateError>)>;

/// The engine of pair lists and image batches: the pairs `jobs` (positions in `cache`, whose
/// images' files are `paths`) estimated on every core from the cached features — the CNN's
/// pose (`cnn`, by job) where an image is too small for XFeat, [`estimate_detected_pair`]
/// otherwise, `pair` giving each job's record (its names, K). Calls `progress` once a job and
/// stops early (its remaining jobs failed) once `cancel` is set.
#[allow(clippy::too_many_arguments)]
pub(crate) fn estimate_cached(
    cache: &FeatureCache,
    paths: &[Option<&Path>],
    jobs: &[(usize, usize)],
    pair: &(dyn Fn(usize) -> PairRecord + Sync),
    cnn: &(dyn Fn(usize) -> Option<RelativePose> + Sync),
    method: &MethodOptions,
    glue: Option<&LighterGlue>,
    cancel: &super::Cancel,
    progress: &(dyn Fn() + Sync),
) -> Vec<Result<PairEstimate, JobFailure>> {
    jobs.par_iter()
        .enumerate()
        .map(|(j, &(a, b))| {
            if cancel.is_cancelled() {
                return Err(Box::new(("cancelled".to_owned(), None)));
            }
            let features = |k: usize| match cache.get(k) {
                Some(CachedFeatures::Ready(f)) => Ok(f),
                Some(CachedFeatures::Failed(e)) => Err(Box::new((e.clone(), None))),
                Some(CachedFeatures::TooSmall) | None => {
                    let name = paths.get(k).copied().flatten();
                    let name =
                        name.map_or_else(|| format!("image {k}"), |p| p.display().to_string());
                    Err(Box::new((format!("{name}: no features"), None)))
                }
            };
            let too_small = |k: usize| matches!(cache.get(k), Some(CachedFeatures::TooSmall));
            let outcome = if too_small(a) || too_small(b) {
                Ok(PairEstimate::cnn_only(cnn(j).as_ref()))
            } else {
                match (features(a), features(b)) {
                    (Ok(fa), Ok(fb)) => {
                        let files =
                            (paths.get(a).copied().flatten(), paths.get(b).copied().flatten());
                        estimate_detected_pair(
                            &pair(j),
                            (fa, fb),
                            files,
                            cnn(j).as_ref(),
                            method,
                            glue,
                        )
                        .map_err(|e| Box::new((e.to_string(), Some(e))))
                    }
                    (Err(e), _) | (_, Err(e)) => Err(e),
                }
            };
            progress();
            outcome
        })
        .collect()
}

/// Runs of consecutive pairs (`jobs`: each pair's image positions, `None` for a pair without
/// images) such that no run uses more than `max_images` distinct images (at least 2): the
/// feature cache of a long pair list is held one run at a time.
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

/// Runs `features` or `two-stage` (or `cnn`, the plain [`run_pair_list`]) on a pair list.
/// `time_ms` of each record is the run's wall time over the number of pairs. `model` is
/// needed by `cnn` and `two-stage`, `xfeat` by `features` and `two-stage`, `glue` by
/// [`Matcher::LighterGlue`]. With `keep_matches`, the run's `correspondences` hold each
/// pair's matches.
pub fn run_pair_list_method(
    nets: Networks<'_>,
    pairs: &[PairRecord],
    options: &PairListOptions,
    method: &MethodOptions,
    keep_matches: bool,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PairListRun, EstimateError> {
    let Networks { cnn: model, xfeat, glue } = nets;
    let started = Instant::now();
    let need_cnn = method.method != Method::Features;
    let cnn_run = if need_cnn {
        let model = model.ok_or(EstimateError::MissingModel { what: "the CNN" })?;
        Some(run_pair_list(model, pairs, options, progress)?)
    } else {
        None
    };
    if method.method == Method::Cnn {
        return cnn_run.ok_or(EstimateError::Empty);
    }
    if pairs.is_empty() {
        return Err(EstimateError::Empty);
    }
    let xfeat = xfeat.ok_or(EstimateError::MissingModel { what: "XFeat" })?;
    if method.two_stage.matcher == Matcher::LighterGlue && glue.is_none() {
        return Err(EstimateError::MissingModel { what: "LighterGlue" });
    }
    method
        .two_stage
        .check()
        .map_err(|source| EstimateError::Matching { source: Box::new(source) })?;
    // each distinct image once (its position in `images`)
    let mut images: Vec<PathBuf> = Vec::new();
    let mut index: HashMap<PathBuf, usize> = HashMap::new();
    let mut pairs_without_images = Vec::new();
    let mut jobs: Vec<Option<(usize, usize)>> = Vec::with_capacity(pairs.len());
    for (i, pair) in pairs.iter().enumerate() {
        match (&pair.image_a, &pair.image_b) {
            (Some(a), Some(b)) => {
                let mut position = |name: &str| {
                    let path = resolve_image(&options.images_dir, name);
                    *index.entry(path).or_insert_with_key(|p| {
                        images.push(p.clone());
                        images.len() - 1
                    })
                };
                jobs.push(Some((position(a), position(b))));
            }
            (a, _) => {
                if !options.keep_going {
                    return Err(EstimateError::NoImage {
                        pair: i,
                        side: if a.is_none() { "image_a" } else { "image_b" },
                    });
                }
                pairs_without_images.push(i);
                jobs.push(None);
            }
        }
    }
    // (images too small for XFeat are kept only for two-stage, which gives them the CNN's pose)
    let keep_small = method.method == Method::TwoStage;
    let done = std::sync::atomic::AtomicUsize::new(0);
    // Per pair: the estimate, or why there is none (with the intrinsics error that stops a
    // run without `keep_going`).
    type Outcome = Result<PairEstimate, Box<(FailedPair, Option<EstimateError>)>>;
    let mut outcomes: Vec<Outcome> = Vec::with_capacity(pairs.len());
    // The features of at most `max_images` images are held at once: runs of consecutive
    // pairs, each run's images detected before its pairs are matched (an image that two runs
    // share is detected twice).
    let max_images = method.two_stage.cached_images();
    for run in feature_runs(&jobs, max_images) {
        let mut used: Vec<usize> =
            jobs[run.clone()].iter().flatten().flat_map(|&(a, b)| [a, b]).collect();
        used.sort_unstable();
        used.dedup();
        let local: HashMap<usize, usize> = used.iter().enumerate().map(|(l, &g)| (g, l)).collect();
        let some: Vec<PathBuf> = used.iter().map(|&g| images[g].clone()).collect();
        let cache = FeatureCache::compute(xfeat, &some, options, keep_small, progress)?;
        let paths: Vec<Option<&Path>> = some.iter().map(|p| Some(p.as_path())).collect();
        // the run's pairs with images, as positions in its cache
        let with_images: Vec<usize> = run.clone().filter(|&i| jobs[i].is_some()).collect();
        let local_jobs: Vec<(usize, usize)> = with_images
            .iter()
            .filter_map(|&i| jobs[i].map(|(a, b)| (local[&a], local[&b])))
            .collect();
        let cnn = |j: usize| {
            let rec = &cnn_run.as_ref()?.records[with_images[j]];
            RelativePose::from_raw(rec.q?, rec.t?).ok()
        };
        let tick = || {
            let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            progress(Progress { done: n, total: pairs.len() });
        };
        let mut estimated = estimate_cached(
            &cache,
            &paths,
            &local_jobs,
            &|j| pairs[with_images[j]].clone(),
            &cnn,
            method,
            glue,
            &options.cancel,
            &tick,
        )
        .into_iter();
        let chunk: Vec<Outcome> = run
            .clone()
            .map(|i| {
                let fail =
                    |reason: String, e| Box::new((FailedPair { pair: i, reason, error: true }, e));
                if jobs[i].is_none() {
                    return Err(fail("no image path".to_owned(), None));
                }
                match estimated.next() {
                    Some(Ok(e)) => Ok(e),
                    Some(Err(f)) => {
                        let (reason, e) = *f;
                        Err(fail(reason, e))
                    }
                    None => Err(fail("not estimated".to_owned(), None)),
                }
            })
            .collect();
        outcomes.extend(chunk);
    }
    if options.cancel.is_cancelled() {
        return Err(EstimateError::Cancelled);
    }
    let total_s = started.elapsed().as_secs_f64();
    let per_pair_ms = total_s * 1e3 / pairs.len() as f64;
    let mut records = Vec::with_capacity(pairs.len());
    let mut failed_pairs = Vec::new();
    let mut correspondences = Vec::with_capacity(if keep_matches { pairs.len() } else { 0 });
    for (i, (pair, outcome)) in pairs.iter().zip(outcomes).enumerate() {
        match outcome {
            Ok(e) => {
                if e.pose.is_none() {
                    failed_pairs.push(FailedPair {
                        pair: i,
                        reason: e.no_pose_reason(),
                        error: false,
                    });
                }
                let estimate = e.into_estimate(&options.method, pair, per_pair_ms);
                records.push(estimate.record);
                if keep_matches {
                    correspondences.push(estimate.correspondences);
                }
            }
            Err(failure) => match *failure {
                (_, Some(e)) if !options.keep_going => return Err(e),
                (failure, _) => {
                    if keep_matches {
                        correspondences.push(None);
                    }
                    failed_pairs.push(failure);
                    records.push(EstimateRecord::new(&options.method, pair, None, per_pair_ms));
                }
            },
        }
    }
    let image_failures: Vec<ImageFailure> = cnn_run.map(|r| r.image_failures).unwrap_or_default();
    let stats = RunStats { total_s, ..RunStats::default() };
    Ok(PairListRun {
        records,
        image_failures,
        pairs_without_images,
        failed_pairs,
        stats,
        correspondences,
    })
}

#[cfg(test)]
mod tests {
    use super::super::method::TwoStageOptions;
    use super::*;
    use crate::model::Model;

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

    #[test]
    fn a_pair_list_beyond_the_cache_gives_the_same_records() {
        use crate::features::{LighterGlue, XFeat};
        use crate::model::ModelOptions;
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures/data/dtu_scan24_384/images");
        let image = |k: usize| Some(dir.join(format!("{k:06}.png")).display().to_string());
        let pairs: Vec<PairRecord> = [(0, 1), (1, 2), (0, 2), (3, 4), (2, 3)]
            .iter()
            .map(|&(a, b)| PairRecord {
                image_a: image(a),
                image_b: image(b),
                ..PairRecord::default()
            })
            .collect();
        let options = ModelOptions::default().with_threads(2);
        let model = Model::embedded_default(&options).unwrap();
        let mut method = MethodOptions {
            method: Method::TwoStage,
            two_stage: TwoStageOptions { max_keypoints: 1024, ..TwoStageOptions::default() },
            intrinsics: Default::default(),
        };
        let xfeat = XFeat::embedded(&options, method.two_stage.xfeat_options()).unwrap();
        let glue = LighterGlue::embedded(&options).unwrap();
        let nets = Networks { cnn: Some(&model), xfeat: Some(&xfeat), glue: Some(&glue) };
        let list = PairListOptions {
            method: "m".to_owned(),
            images_dir: PathBuf::new(),
            keep_going: false,
            cache: true,
            cancel: super::super::Cancel::new(),
        };
        let whole = run_pair_list_method(nets, &pairs, &list, &method, false, &|_| ()).unwrap();
        // two images at a time: five stretches, images detected again in each
        method.two_stage.feature_cache_bytes = 0;
        let runs = run_pair_list_method(nets, &pairs, &list, &method, false, &|_| ()).unwrap();
        for (a, b) in whole.records.iter().zip(&runs.records) {
            assert_eq!((&a.source, a.inliers, a.q), (&b.source, b.inliers, b.q));
        }
        assert_eq!(whole.records.len(), 5);
    }
}
