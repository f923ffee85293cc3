//! Images in memory or files, by any method: one pair (`relpose infer a b`, the Python
//! `Estimator.estimate`) and many pairs over a set of images (`Estimator.estimate_batch`),
//! through the one engine ([`super::engine`]), with the estimate records a pair list gives.

use std::ops::ControlFlow;
use std::path::Path;

use image::RgbImage;
use nalgebra::Matrix3;

use super::config::{MethodOptions, Networks};
use super::engine::{RunControl, estimate_jobs};
use super::{Estimate, EstimateError};
use crate::preprocess::PreprocessError;
use crate::records::PairRecord;
use crate::source::{Cancel, ImageSource, Progress};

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

/// An [`InputImage`] under the name its pair record gives it.
struct Named<'a> {
    input: &'a InputImage<'a>,
    name: &'a Option<String>,
}

impl ImageSource for Named<'_> {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        Ok(self.input.image.clone())
    }
    fn label(&self) -> String {
        self.name.clone().unwrap_or_else(|| "image".to_owned())
    }
    fn path(&self) -> Option<&Path> {
        self.input.path
    }
    fn given_k(&self) -> Option<Matrix3<f64>> {
        self.input.k
    }
}

/// The estimate of `method` on images `a` and `b` of `pair` (whose `image_a` / `image_b`
/// name them, and whose `k_a` / `k_b` are used first), with the [`Networks`] the method
/// needs: its record and, for a pose from matches, the correspondences it was solved on. A
/// method that finds no pose gives a failed record (`q`, `t` null), not an error. The CNN
/// encodes the two images as one pair, without the cache.
pub fn estimate_images(
    nets: Networks<'_>,
    method: &MethodOptions,
    record_method: &str,
    pair: &PairRecord,
    a: &InputImage<'_>,
    b: &InputImage<'_>,
) -> Result<Estimate, EstimateError> {
    let images = [Named { input: a, name: &pair.image_a }, Named { input: b, name: &pair.image_b }];
    let control = RunControl { keep_going: false, cache: false, cancel: Cancel::new() };
    let run = estimate_jobs(
        nets,
        method,
        &images,
        &[Some((0, 1))],
        std::slice::from_ref(pair),
        &control,
        &|_| {},
    )?;
    let ms = run.stats.total_s * 1e3;
    match run.outcomes.into_iter().next() {
        Some(Ok(found)) => Ok(found.into_estimate(record_method, pair, ms)),
        Some(Err(failure)) => Err(failure.into_error()),
        None => Err(EstimateError::NotEstimated { reason: "no outcome".to_owned() }),
    }
}

/// The estimates of `method` (records, and the matches of poses from matches) on the pairs
/// `jobs` (positions in `images`), each image decoded, encoded by the CNN and detected by
/// XFeat once: what [`estimate_images`] gives per pair, for many pairs over shared images.
/// Intrinsics come from `method.intrinsics` and the EXIF of images that are files (there is
/// no pair list). With `keep_going`, a pair whose image cannot be read, or that the method
/// cannot estimate for any other reason than finding no pose, gives `None`; otherwise that
/// is the error. A pair the method finds no pose for is a failed record (`q`, `t` null), as
/// in a pair list. `progress` is called as images and pairs are done; breaking from it
/// cancels the run ([`EstimateError::Cancelled`]).
pub fn estimate_image_pairs<S: ImageSource>(
    nets: Networks<'_>,
    method: &MethodOptions,
    record_method: &str,
    images: &[S],
    jobs: &[(usize, usize)],
    keep_going: bool,
    progress: &(dyn Fn(Progress) -> ControlFlow<()> + Sync),
) -> Result<Vec<Option<Estimate>>, EstimateError> {
    // each job's pair record: its images' names
    let pairs: Vec<PairRecord> = jobs
        .iter()
        .map(|&(a, b)| PairRecord {
            image_a: images.get(a).map(ImageSource::label),
            image_b: images.get(b).map(ImageSource::label),
            ..PairRecord::default()
        })
        .collect();
    let control = RunControl { keep_going, cache: true, cancel: Cancel::new() };
    let report = |p: Progress| {
        if progress(p).is_break() {
            control.cancel.cancel();
        }
    };
    let all: Vec<Option<(usize, usize)>> = jobs.iter().copied().map(Some).collect();
    let run = estimate_jobs(nets, method, images, &all, &pairs, &control, &report)?;
    let ms = run.stats.total_s * 1e3 / jobs.len().max(1) as f64;
    pairs
        .iter()
        .zip(run.outcomes)
        .map(|(pair, outcome)| match outcome {
            Ok(found) => Ok(Some(found.into_estimate(record_method, pair, ms))),
            // an image unreadable under keep_going, a degenerate CNN output or, with
            // keep_going, a pair the method failed on: no estimate
            Err(failure) if failure.stops && !keep_going => Err(failure.into_error()),
            Err(_) => Ok(None),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::features::{LighterGlue, XFeat};
    use crate::model::{Model, ModelError, ModelOptions};
    use crate::pipeline::config::Method;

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
            let Estimate { record, correspondences, .. } = estimate.as_ref().unwrap();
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
