//! Images in memory (or files) by any method: one pair (`relpose infer a b`, the Python
//! `Estimator.estimate`) and many pairs over a set of images (`Estimator.estimate_batch`),
//! with the same estimate records as a pair list gives.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use image::RgbImage;
use nalgebra::Matrix3;

use super::feature_cache::{FeatureCache, estimate_cached, is_too_small};
use super::intrinsics::{ImageRef, resolve_pair_intrinsics};
use super::method::{Method, MethodOptions, Networks};
use super::two_stage::{PairEstimate, estimate_pair};
use super::{Cancel, Estimate, EstimateError, PairListOptions};
use crate::camera::ImageSize;
use crate::features::FeatureError;
use crate::model::{ImageSource, ModelError, PairOptions, PairOutcome, Progress};
use crate::records::{EstimateRecord, PairRecord};

/// One image of the pair.
#[derive(Debug, Clone, Copy)]
pub struct InputImage<'a> {
    /// The decoded image.
    pub image: &'a RgbImage,
    /// Its file, for the EXIF focal length (`None` for an image that is not a file).
    pub path: Option<&'a Path>,
    /// K given for it (pixels of the image upright, as decoded: EXIF orientation applied).
    pub k: Option<Matrix3<f64>>,
}

fn image_ref<'a>(i: &InputImage<'a>, name: &'a Option<String>) -> ImageRef<'a> {
    ImageRef {
        name: name.as_deref().unwrap_or_default(),
        path: i.path,
        size: ImageSize::new(i.image.width(), i.image.height()),
        k: i.k,
    }
}

/// The estimate of `method` on images `a` and `b` of `pair` (whose `image_a` / `image_b`
/// name them, and whose `k_a` / `k_b` are used first), with the [`Networks`] the method
/// needs: its record and, for a pose from matches, the correspondences it was solved on. A
/// method that finds no pose gives a failed record (`q`, `t` null), not an error.
pub fn estimate_images(
    nets: Networks<'_>,
    method: &MethodOptions,
    record_method: &str,
    pair: &PairRecord,
    a: &InputImage<'_>,
    b: &InputImage<'_>,
) -> Result<Estimate, EstimateError> {
    let Networks { cnn: model, xfeat, glue } = nets;
    let started = Instant::now();
    let cnn = match method.method {
        Method::Features => None,
        Method::Cnn | Method::TwoStage => {
            let model = model.ok_or(EstimateError::MissingModel { what: "the CNN" })?;
            Some(model.estimate(a.image, b.image)?)
        }
    };
    if method.method == Method::Cnn {
        let ms = started.elapsed().as_secs_f64() * 1e3;
        let record = EstimateRecord::new(record_method, pair, cnn.as_ref(), ms);
        return Ok(Estimate { record, correspondences: None });
    }
    let xfeat = xfeat.ok_or(EstimateError::MissingModel { what: "XFeat" })?;
    let detect = |i: &InputImage<'_>, name: &Option<String>| {
        xfeat.detect(i.image).map_err(|e| match e {
            FeatureError::Model(m) => EstimateError::Model(m),
            other => EstimateError::Features {
                image: name.clone().unwrap_or_else(|| "image".to_owned()),
                source: Box::new(other),
            },
        })
    };
    let (fa, fb) = rayon::join(|| detect(a, &pair.image_a), || detect(b, &pair.image_b));
    let (fa, fb) = match (fa, fb) {
        (Ok(fa), Ok(fb)) => (fa, fb),
        // an image below XFeat's 32-pixel cell: two-stage falls back to the CNN's pose
        (Err(e), _) | (_, Err(e)) if method.method == Method::TwoStage && is_too_small(&e) => {
            let ms = started.elapsed().as_secs_f64() * 1e3;
            return Ok(PairEstimate::cnn_only(cnn.as_ref()).into_estimate(record_method, pair, ms));
        }
        (fa, fb) => (fa?, fb?),
    };
    let (ia, ib) = (image_ref(a, &pair.image_a), image_ref(b, &pair.image_b));
    let k = resolve_pair_intrinsics(pair, &ia, &ib, &method.intrinsics)?;
    let e = estimate_pair(&fa, &fb, k.as_ref(), cnn.as_ref(), &method.two_stage, glue)?;
    Ok(e.into_estimate(record_method, pair, started.elapsed().as_secs_f64() * 1e3))
}

/// The estimates of `method` (records, and the matches of poses from matches) on the pairs
/// `jobs` (positions in `images`), each image decoded, encoded by the CNN and detected by
/// XFeat once: what [`estimate_images`] gives per pair, for many pairs over shared images. Intrinsics come from `method.intrinsics`
/// and the EXIF of images that are files (there is no pair list). With `keep_going`, a pair
/// whose image cannot be read, or that the method cannot estimate for any other reason than
/// finding no pose, gives `None`; otherwise that is the error. A pair the method finds no
/// pose for is a failed record (`q`, `t` null), as in a pair list. `progress` is called as
/// images and pairs are done; breaking from it cancels the run
/// ([`EstimateError::Cancelled`]).
pub fn estimate_image_pairs<S: ImageSource>(
    nets: Networks<'_>,
    method: &MethodOptions,
    record_method: &str,
    images: &[S],
    jobs: &[(usize, usize)],
    keep_going: bool,
    progress: &(dyn Fn(Progress) -> ControlFlow<()> + Sync),
) -> Result<Vec<Option<Estimate>>, EstimateError> {
    let Networks { cnn: model, xfeat, glue } = nets;
    let started = Instant::now();
    for (i, &(a, b)) in jobs.iter().enumerate() {
        if let Some(index) = [a, b].into_iter().find(|&k| k >= images.len()) {
            return Err(ModelError::PairIndex { pair: i, index, count: images.len() }.into());
        }
    }
    let pair_record = |&(a, b): &(usize, usize)| PairRecord {
        image_a: Some(images[a].label()),
        image_b: Some(images[b].label()),
        ..PairRecord::default()
    };
    let cnn = match method.method {
        Method::Features => None,
        Method::Cnn | Method::TwoStage => {
            let model = model.ok_or(EstimateError::MissingModel { what: "the CNN" })?;
            let run = model
                .estimate_pairs_until(images, jobs, &PairOptions { keep_going }, progress)
                .map_err(|e| match e {
                    ModelError::Interrupted { .. } => EstimateError::Cancelled,
                    other => other.into(),
                })?;
            Some(run.estimates)
        }
    };
    let per_pair_ms = |started: Instant| started.elapsed().as_secs_f64() * 1e3 / jobs.len() as f64;
    if method.method == Method::Cnn {
        let ms = per_pair_ms(started);
        let outcomes = cnn.unwrap_or_default();
        return Ok(jobs
            .iter()
            .zip(outcomes)
            .map(|(job, outcome)| match outcome {
                PairOutcome::Estimated(pose) => {
                    let record =
                        EstimateRecord::new(record_method, &pair_record(job), Some(&pose), ms);
                    Some(Estimate { record, correspondences: None })
                }
                PairOutcome::Failed(_) => None,
            })
            .collect());
    }
    let xfeat = xfeat.ok_or(EstimateError::MissingModel { what: "XFeat" })?;
    method
        .two_stage
        .check()
        .map_err(|source| EstimateError::Matching { source: Box::new(source) })?;
    let cancel = Cancel::new();
    let options = PairListOptions {
        method: record_method.to_owned(),
        images_dir: Default::default(),
        keep_going,
        cache: true,
        cancel: cancel.clone(),
    };
    let report = |p: Progress| {
        if progress(p).is_break() {
            cancel.cancel();
        }
    };
    let two_stage = method.method == Method::TwoStage;
    let cache = FeatureCache::compute(xfeat, images, &options, two_stage, &report)?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let tick = || {
        let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        report(Progress { done: n, total: jobs.len() });
    };
    let paths: Vec<Option<&Path>> = images.iter().map(ImageSource::path).collect();
    let cnn_pose = |j: usize| cnn.as_ref().and_then(|c| c[j].pose().copied());
    let outcomes = estimate_cached(
        &cache,
        &paths,
        jobs,
        &|j| pair_record(&jobs[j]),
        &cnn_pose,
        method,
        glue,
        &cancel,
        &tick,
    );
    // an image unreadable under keep_going (compute returned the error otherwise) or, with
    // keep_going, a pair the method failed on: no record
    let outcomes: Vec<Result<Option<PairEstimate>, EstimateError>> = outcomes
        .into_iter()
        .map(|o| match o {
            Ok(e) => Ok(Some(e)),
            Err(f) => match f.1 {
                Some(e) if !keep_going || matches!(e, EstimateError::Cancelled) => Err(e),
                _ => Ok(None),
            },
        })
        .collect();
    if cancel.is_cancelled() {
        return Err(EstimateError::Cancelled);
    }
    let ms = per_pair_ms(started);
    jobs.iter()
        .zip(outcomes)
        .map(|(job, outcome)| {
            Ok(outcome?.map(|e| e.into_estimate(record_method, &pair_record(job), ms)))
        })
        .collect()
}

/// The CNN's name in the records: `cnn:default` (the embedded model) or `cnn:<folder name>`.
pub fn cnn_name(model_dir: Option<&Path>) -> String {
    match model_dir {
        None => "cnn:default".to_owned(),
        Some(dir) => {
            let name = dir
                .canonicalize()
                .ok()
                .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
            format!("cnn:{}", name.unwrap_or_else(|| dir.display().to_string()))
        }
    }
}

/// The method name in the records: `cnn:<model>`, `features:xfeat` or `two-stage:<model>`,
/// with `cnn` the [`cnn_name`].
pub fn record_method_name(method: Method, cnn: &str) -> String {
    match method {
        Method::Cnn => cnn.to_owned(),
        Method::Features => "features:xfeat".to_owned(),
        Method::TwoStage => format!("two-stage:{}", cnn.trim_start_matches("cnn:")),
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::features::{LighterGlue, XFeat};
    use crate::model::{Model, ModelOptions};

    fn example(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example").join(name)
    }

    #[test]
    fn batches_give_the_single_pair_records_and_check_their_indices() {
        let options = ModelOptions::default().with_threads(2);
        let method = MethodOptions {
            method: Method::TwoStage,
            two_stage: Default::default(),
            intrinsics: Default::default(),
        };
        let model = Model::embedded_default(&options).unwrap();
        let xfeat = XFeat::embedded(&options, method.two_stage.xfeat_options()).unwrap();
        let glue = LighterGlue::embedded(&options).unwrap();
        let nets = Networks { cnn: Some(&model), xfeat: Some(&xfeat), glue: Some(&glue) };
        let (a, b) = (example("dtu_scan24_000.png"), example("dtu_scan24_010.png"));
        let missing = example("missing.png");
        let images = vec![a.clone(), b.clone(), missing];
        let go = |_: Progress| ControlFlow::Continue(());
        let batch =
            estimate_image_pairs(nets, &method, "m", &images, &[(0, 1), (1, 0), (0, 2)], true, &go)
                .unwrap();
        assert_eq!(batch.len(), 3);
        assert!(batch[2].is_none(), "the unreadable image's pair");
        for (estimate, (x, y)) in batch.iter().zip([(&a, &b), (&b, &a)]) {
            let Estimate { record, correspondences } = estimate.as_ref().unwrap();
            let (ix, iy) =
                (crate::preprocess::load_rgb(x).unwrap(), crate::preprocess::load_rgb(y).unwrap());
            let pair = PairRecord {
                image_a: Some(x.display().to_string()),
                image_b: Some(y.display().to_string()),
                ..PairRecord::default()
            };
            let single = estimate_images(
                nets,
                &method,
                "m",
                &pair,
                &InputImage { image: &ix, path: Some(x), k: None },
                &InputImage { image: &iy, path: Some(y), k: None },
            )
            .unwrap();
            // the matches of the pose come with it, as in a single estimate
            assert_eq!(correspondences, &single.correspondences);
            let one = single.record;
            assert_eq!((&record.source, record.inliers), (&one.source, one.inliers));
            assert_eq!(record.image_a, one.image_a);
            for (u, v) in record.q.unwrap().iter().zip(one.q.unwrap().iter()) {
                assert!((u - v).abs() < 1e-6, "{record:?} {one:?}");
            }
        }
        // without keep_going the unreadable image is the error; a position past the list too
        assert!(estimate_image_pairs(nets, &method, "m", &images, &[(0, 2)], false, &go).is_err());
        let err =
            estimate_image_pairs(nets, &method, "m", &images, &[(0, 3)], true, &go).unwrap_err();
        assert!(
            matches!(err, EstimateError::Model(ModelError::PairIndex { index: 3, .. })),
            "{err}"
        );
        // breaking from progress cancels
        let stop = |_: Progress| ControlFlow::Break(());
        let err = estimate_image_pairs(nets, &method, "m", &images[..2], &[(0, 1)], false, &stop)
            .unwrap_err();
        assert!(matches!(err, EstimateError::Cancelled), "{err}");
    }
}
