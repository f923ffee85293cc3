//! Pair lists (`relpose infer --pairs`, `relpose eval`, the Python `Estimator.estimate_pairs`):
//! each pair record's images resolved against the list's folder and each distinct image
//! named once, the engine run on them ([`super::engine`]), and one estimate record per pair,
//! with every pair that has no estimate and why.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::EstimateError;
use super::config::{MethodOptions, Networks};
use super::correspondences::Correspondences;
use super::engine::{Found, RunControl, estimate_jobs};
use crate::model::RunStats;
use crate::records::{EstimateRecord, PairRecord};
use crate::source::{ImageFailure, Progress};

/// How a pair list is run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PairListOptions {
    /// Folder that relative image paths are relative to.
    pub images_dir: PathBuf,
    /// What unreadable images do, the CNN's cache and the cancel flag.
    pub control: RunControl,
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
    /// Counts and timings of the run.
    pub stats: RunStats,
    /// Asked for ([`super::Estimator::run_pair_list_with_matches`]): per pair, the matches a
    /// pose from matches was solved on (`None` for the CNN's pose and failures); otherwise
    /// empty.
    pub correspondences: Vec<Option<Correspondences>>,
}

/// Resolves an image path of a pair list against `images_dir`.
pub fn resolve_image(images_dir: &Path, image: &str) -> PathBuf {
    let p = Path::new(image);
    if p.is_absolute() { p.to_path_buf() } else { images_dir.join(p) }
}

/// Runs `method` (with the networks `nets`) on every pair of `pairs`, the records named
/// `record_method`. `time_ms` of each record is the run's wall time divided by the number of
/// pairs (the caches share work between pairs). With `keep_matches`, the run's
/// `correspondences` hold each pair's matches.
pub(crate) fn run_pair_list(
    nets: Networks<'_>,
    method: &MethodOptions,
    record_method: &str,
    pairs: &[PairRecord],
    options: &PairListOptions,
    keep_matches: bool,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PairListRun, EstimateError> {
    if pairs.is_empty() {
        return Err(EstimateError::Empty);
    }
    let keep_going = options.control.keep_going;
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
                if !keep_going {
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
    let run = estimate_jobs(nets, method, &images, &jobs, pairs, &options.control, progress)?;
    let per_pair_ms = run.stats.total_s * 1e3 / pairs.len() as f64;
    let mut records = Vec::with_capacity(pairs.len());
    let mut failed_pairs = Vec::new();
    let mut correspondences = Vec::with_capacity(if keep_matches { pairs.len() } else { 0 });
    for (i, (pair, outcome)) in pairs.iter().zip(run.outcomes).enumerate() {
        match outcome {
            Ok(found) => {
                if let Found::Pair(e) = &found
                    && e.pose.is_none()
                {
                    failed_pairs.push(FailedPair {
                        pair: i,
                        reason: e.no_pose_reason(),
                        error: false,
                    });
                }
                let estimate = found.into_estimate(record_method, pair, per_pair_ms);
                records.push(estimate.record);
                if keep_matches {
                    correspondences.push(estimate.correspondences);
                }
            }
            Err(failure) => {
                let failure = *failure;
                if failure.stops
                    && !keep_going
                    && let Some(e) = failure.error
                {
                    return Err(e);
                }
                if keep_matches {
                    correspondences.push(None);
                }
                failed_pairs.push(FailedPair { pair: i, reason: failure.reason, error: true });
                records.push(EstimateRecord::new(record_method, pair, None, per_pair_ms));
            }
        }
    }
    Ok(PairListRun {
        records,
        image_failures: run.image_failures,
        pairs_without_images,
        failed_pairs,
        stats: run.stats,
        correspondences,
    })
}

#[cfg(test)]
mod tests {
    use image::RgbImage;

    use super::*;
    use crate::model::{Model, ModelOptions};
    use crate::pipeline::config::{Method, TwoStageOptions};
    use crate::source::Cancel;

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
            images_dir: dir.to_path_buf(),
            control: RunControl { keep_going, cache, cancel: Cancel::new() },
        }
    }

    /// The CNN alone on a pair list.
    fn cnn_list(
        m: &Model,
        pairs: &[PairRecord],
        options: &PairListOptions,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PairListRun, EstimateError> {
        let nets = Networks { cnn: Some(m), ..Networks::default() };
        let method = MethodOptions {
            method: Method::Cnn,
            two_stage: TwoStageOptions::default(),
            intrinsics: Default::default(),
        };
        run_pair_list(nets, &method, "cnn:tiny", pairs, options, false, progress)
    }

    #[test]
    fn keep_going_works_without_the_cache_too() {
        let m = tiny();
        let dir = tempfile::tempdir().unwrap();
        let pairs = list(dir.path(), 4, true);
        let failed =
            |run: &PairListRun| -> Vec<bool> { run.records.iter().map(|r| r.failed).collect() };
        let cached = cnn_list(&m, &pairs, &options(dir.path(), true, true), &|_| {}).unwrap();
        let naive = cnn_list(&m, &pairs, &options(dir.path(), true, false), &|_| {}).unwrap();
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
                cnn_list(&m, &pairs, &options(dir.path(), false, cache), &|_| {}).unwrap_err();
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
            let err = cnn_list(&m, &pairs, &opts, &|p| {
                steps.lock().unwrap().push(p.done);
                opts.control.cancel.cancel();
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
        opts.control.cancel.cancel();
        let err = cnn_list(&m, &pairs, &opts, &|_| panic!("no progress expected")).unwrap_err();
        assert!(matches!(err, EstimateError::Cancelled));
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
        let list = PairListOptions::default();
        let whole = run_pair_list(nets, &method, "m", &pairs, &list, false, &|_| ()).unwrap();
        // two images at a time: five stretches, images detected again in each
        method.two_stage.feature_cache_bytes = 0;
        let runs = run_pair_list(nets, &method, "m", &pairs, &list, false, &|_| ()).unwrap();
        for (a, b) in whole.records.iter().zip(&runs.records) {
            assert_eq!((&a.source, a.inliers, a.q), (&b.source, b.inliers, b.q));
        }
        assert_eq!(whole.records.len(), 5);
    }
}
