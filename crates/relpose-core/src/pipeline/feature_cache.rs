//! The feature cache: XFeat's features of each distinct image of a run computed once
//! ([`FeatureCache`]), and the pairs whose features are at hand estimated from it on every
//! core (`estimate_cached`: the intrinsics of each pair, then [`super::two_stage`]).

use std::time::Instant;

use rayon::prelude::*;

use super::EstimateError;
use super::config::MethodOptions;
use super::engine::{JobFailure, RunControl};
use super::intrinsics::{ImageRef, resolve_pair_intrinsics};
use super::two_stage::{PairEstimate, estimate_pair};
use crate::features::{FeatureError, Features, LighterGlue, XFeat};
use crate::pose::RelativePose;
use crate::records::PairRecord;
use crate::source::{Cancel, ImageSource, Progress};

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
        options: &RunControl,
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
/// `k_a`/`k_b`, then K given with the images, then `method.intrinsics`, then the EXIF of the
/// images' files; the record's image names are the keys of the intrinsics file), then
/// [`estimate_pair`].
fn estimate_detected_pair<S: ImageSource>(
    pair: &PairRecord,
    (fa, fb): (&Features, &Features),
    (a, b): (&S, &S),
    cnn: Option<&RelativePose>,
    method: &MethodOptions,
    glue: Option<&LighterGlue>,
) -> Result<PairEstimate, EstimateError> {
    let (name_a, name_b) =
        (pair.image_a.as_deref().unwrap_or_default(), pair.image_b.as_deref().unwrap_or_default());
    let ia = ImageRef { name: name_a, path: a.path(), size: fa.image_size, k: a.given_k() };
    let ib = ImageRef { name: name_b, path: b.path(), size: fb.image_size, k: b.given_k() };
    let k = resolve_pair_intrinsics(pair, &ia, &ib, &method.intrinsics)?;
    estimate_pair(fa, fb, k.as_ref(), cnn, &method.two_stage, glue)
}

/// The pairs `jobs` (positions in `cache`, computed from `images`) estimated on every core
/// from the cached features: the CNN's pose (`cnn`, by job) where an image is too small for
/// XFeat, otherwise the pair's intrinsics and [`estimate_pair`], `pair` giving each job's
/// record (its names, K). A job whose image has no features fails without an error; one the
/// method fails on (rejected intrinsics) fails with its error. Calls `progress` once a job
/// and stops early (its remaining jobs failed) once `cancel` is set.
#[allow(clippy::too_many_arguments)]
pub(crate) fn estimate_cached<'p, S: ImageSource>(
    cache: &FeatureCache,
    images: &[S],
    jobs: &[(usize, usize)],
    pair: &(dyn Fn(usize) -> &'p PairRecord + Sync),
    cnn: &(dyn Fn(usize) -> Option<RelativePose> + Sync),
    method: &MethodOptions,
    glue: Option<&LighterGlue>,
    cancel: &Cancel,
    progress: &(dyn Fn() + Sync),
) -> Vec<Result<PairEstimate, Box<JobFailure>>> {
    jobs.par_iter()
        .enumerate()
        .map(|(j, &(a, b))| {
            if cancel.is_cancelled() {
                return Err(JobFailure::new("cancelled".to_owned(), None));
            }
            let features = |k: usize| match cache.get(k) {
                Some(CachedFeatures::Ready(f)) => Ok(f),
                Some(CachedFeatures::Failed(e)) => Err(JobFailure::new(e.clone(), None)),
                Some(CachedFeatures::TooSmall) | None => {
                    let name = images.get(k).and_then(ImageSource::path);
                    let name =
                        name.map_or_else(|| format!("image {k}"), |p| p.display().to_string());
                    Err(JobFailure::new(format!("{name}: no features"), None))
                }
            };
            let too_small = |k: usize| matches!(cache.get(k), Some(CachedFeatures::TooSmall));
            let outcome = if too_small(a) || too_small(b) {
                Ok(PairEstimate::cnn_only(cnn(j).as_ref()))
            } else {
                match (features(a), features(b)) {
                    (Ok(fa), Ok(fb)) => estimate_detected_pair(
                        pair(j),
                        (fa, fb),
                        (&images[a], &images[b]),
                        cnn(j).as_ref(),
                        method,
                        glue,
                    )
                    .map_err(|e| JobFailure::new(e.to_string(), Some(e))),
                    (Err(e), _) | (_, Err(e)) => Err(e),
                }
            };
            progress();
            outcome
        })
        .collect()
}
