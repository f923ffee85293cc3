//! The methods of `relpose infer/eval --method`: `cnn` (the Siamese model alone),
//! `features` (XFeat matches and the robust solver of [`crate::geometry`]) and `two-stage`
//! (the CNN's pose first, then matches refined with it as the prior).
//!
//! Two-stage, per pair: (1) the CNN pose (the Siamese cache); (2) XFeat features of each
//! image, once per run (up to [`DEFAULT_MAX_KEYPOINTS`] each); (3) plain matching
//! ([`Matcher`]: LighterGlue by default, or mutual nearest neighbours) of the best
//! [`DEFAULT_KEYPOINTS`] solved by LO-RANSAC; when that pose is weak (fewer than
//! [`TwoStageOptions::guided_below`] inliers, or LighterGlue's mean probability over them
//! below [`TwoStageOptions::min_match_score`]), all keypoints matched again; when it still
//! has fewer than `guided_below` inliers, (4) the same matches solved with the CNN pose as
//! the [`PosePrior`], and mutual-nearest-neighbour matches restricted to candidates near the
//! CNN's epipolar geometry (a band of [`TwoStageOptions::guide_sigmas`] prior sigmas) solved
//! with it too: a pose whose rotation is within [`TwoStageOptions::agree_sigmas`] sigmas of
//! the CNN's is preferred, then the most inliers; (5) the decision: the matches' pose when it
//! has at least [`TwoStageOptions::min_inliers`] inliers and is not weak by its scores, else
//! the CNN's (`features`, without a CNN: the best pose of the matches, unless it has fewer
//! than [`TwoStageOptions::required_inliers`]). Each estimate says where it came from ([`EstimateSource`]), how sure it is
//! (`confidence`) and which intrinsics it used ([`IntrinsicsSource`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use super::confidence::{MatchEvidence, cnn_confidence};
use super::intrinsics::{ImageRef, IntrinsicsOptions, resolve_pair_intrinsics};
pub use super::intrinsics::{IntrinsicsSource, PairIntrinsics};
use super::{
    EstimateError, FailedPair, PairListOptions, PairListRun, resolve_image, run_pair_list,
};
use crate::camera::ImageSize;
use crate::features::{
    FeatureError, Features, LighterGlue, LighterGlueOptions, MatchOptions, XFeat, XFeatOptions,
    match_descriptors,
};
use crate::geometry::{self, PosePrior, RansacOptions};
use crate::model::{ImageFailure, ImageSource, Model, Progress, RunStats};
use crate::pose::RelativePose;
use crate::records::{EstimateRecord, PairRecord};

/// Which estimator a pair list runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// The Siamese CNN alone.
    Cnn,
    /// XFeat matches and the robust solver (no CNN).
    Features,
    /// The CNN's pose as the prior of matching and solving, the CNN where matching fails.
    TwoStage,
}

impl Method {
    /// The name on the command line and in the records (`cnn`, `features`, `two-stage`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cnn => "cnn",
            Self::Features => "features",
            Self::TwoStage => "two-stage",
        }
    }
}

impl FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "cnn" => Ok(Self::Cnn),
            "features" => Ok(Self::Features),
            "two-stage" | "two_stage" => Ok(Self::TwoStage),
            other => Err(format!("unknown method {other:?}; expected cnn, features or two-stage")),
        }
    }
}

/// How the features of a pair are matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Matcher {
    /// Mutual nearest neighbours of the descriptors (XFeat's `match`).
    Mnn,
    /// LighterGlue, XFeat's learned matcher (the default).
    #[default]
    LighterGlue,
}

impl Matcher {
    /// The name on the command line (`mnn`, `lighterglue`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Mnn => "mnn",
            Self::LighterGlue => "lighterglue",
        }
    }
}

impl FromStr for Matcher {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "mnn" => Ok(Self::Mnn),
            "lighterglue" | "lg" => Ok(Self::LighterGlue),
            other => Err(format!("unknown matcher {other:?}; expected mnn or lighterglue")),
        }
    }
}

/// Where an estimate's pose came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimateSource {
    /// Feature matches and the robust solver (with the CNN prior in two-stage).
    Matches,
    /// The CNN.
    Cnn,
}

impl EstimateSource {
    /// `matches` or `cnn`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Matches => "matches",
            Self::Cnn => "cnn",
        }
    }
}

/// XFeat keypoints per image matched first by `features` and `two-stage`: LighterGlue's
/// cost grows with the square of the count (0.33 s of CPU per pair at 1024 keypoints on
/// 1536x1024 castle images, 1.1 s at 2048, 3.5 s at 4096; benches/README.md).
pub const DEFAULT_KEYPOINTS: usize = 1024;

/// XFeat keypoints per image matched when the first [`DEFAULT_KEYPOINTS`] give a weak pose
/// (fewer than [`TwoStageOptions::guided_below`] inliers): wide baselines and little
/// texture need more (docs/RESULTS.md, two-stage).
pub const DEFAULT_MAX_KEYPOINTS: usize = 4096;

/// XFeat's working resolution in `features` and `two-stage`: images whose longer side exceeds
/// this many pixels are downscaled for detection (keypoints are scaled back to the stored
/// image, and the solver's inlier threshold with them). Every image of the measured sets is
/// at most 1536 pixels wide, so none is affected; a 4608x3072 photograph takes 29 s and
/// 3.5 GB through the full-resolution pipeline (docs/RESULTS.md, two-stage).
pub const DEFAULT_MAX_SIDE: u32 = 1600;

/// [`TwoStageOptions::feature_cache_bytes`]'s default, 4 GiB: about 3,900 images at 4096
/// keypoints (1.1 MB each).
pub const DEFAULT_FEATURE_CACHE_BYTES: usize = 4 << 30;

/// Options of the `features` and `two-stage` methods. Defaults, and how they were chosen:
/// docs/RESULTS.md (two-stage).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoStageOptions {
    /// The matcher of plain (unguided) matching.
    pub matcher: Matcher,
    /// Keypoints per image of the first plain matching (the best scored of the image's).
    pub keypoints: usize,
    /// Keypoints per image of a second plain matching when the first gives fewer than
    /// [`Self::guided_below`] inliers (no second matching when not above `keypoints`). The
    /// features are detected once, with this many.
    pub max_keypoints: usize,
    /// The most memory the feature cache of a pair list takes, bytes: beyond it the list is
    /// run in stretches of consecutive pairs, each stretch's images detected anew
    /// ([`Self::cached_images`]).
    pub feature_cache_bytes: usize,
    /// XFeat's working resolution: the longest image side features are detected at (`None`:
    /// the stored size). The inlier threshold of [`Self::ransac`] grows by the same factor.
    pub max_side: Option<u32>,
    /// LighterGlue's match threshold (with [`Matcher::LighterGlue`]).
    pub lighterglue: LighterGlueOptions,
    /// Mutual-nearest-neighbour matching (as XFeat's `match_xfeat`): plain matching with
    /// [`Matcher::Mnn`], and the CNN-guided re-matching with either matcher (LighterGlue
    /// cannot be restricted to candidate pairs).
    pub matching: MatchOptions,
    /// The robust solver (inlier threshold in pixels of the stored images).
    pub ransac: RansacOptions,
    /// The CNN prior's angular sigma, degrees.
    pub prior_sigma_deg: f64,
    /// Fewer inliers than this and the matches' pose is not trusted: the CNN's is used
    /// (two-stage); `features`, which has no CNN, returns it with its (low) confidence.
    pub min_inliers: usize,
    /// Fewer inliers than this and a pose from matches is never returned: the CNN's instead
    /// (two-stage), a failed pair (features); 0 (the default) asks for nothing
    /// (`--min-inliers`).
    pub required_inliers: usize,
    /// A pose from LighterGlue matches whose inliers' mean matching probability is below
    /// this is not trusted either (nor counted as strong: it gets the second matching, not
    /// the CNN's guide). On shading without texture LighterGlue finds 30-200 consistent
    /// matches at probabilities of 0.2-0.45 that give wrong poses; on texture, 0.5-0.95
    /// (docs/RESULTS.md, two-stage). 0 turns the test off; not used with [`Matcher::Mnn`]
    /// (its scores are cosine similarities).
    pub min_match_score: f64,
    /// Plain matching with fewer inliers than this is matched again with every keypoint (as
    /// is one below [`Self::min_match_score`]) and retried guided by the CNN (two-stage).
    pub guided_below: usize,
    /// Half-width of the guide's epipolar band in prior sigmas.
    pub guide_sigmas: f64,
    /// When matching is weak, poses from matches whose rotation is within this many prior
    /// sigmas of the CNN's are preferred to those that are not (then: most inliers).
    pub agree_sigmas: f64,
    /// Without intrinsics: the focal lengths the matches support are those whose pose has at
    /// least this share of the best-supported pose's inliers (the shared-focal solver's and
    /// the calibrated solver's at each of [`FOCAL_HYPOTHESES`]). Among them the CNN's rotation
    /// chooses when one is within [`Self::prior_sigma_deg`] of it (two-stage), else the one
    /// nearest [`Self::prior_focal`]: where the optical axes meet or are parallel, or the
    /// scene is nearly planar, the matches support a whole range.
    pub min_focal_support: f64,
    /// The focal length preferred without intrinsics or a CNN, as a multiple of the image's
    /// long side.
    pub prior_focal: f64,
}

impl Default for TwoStageOptions {
    fn default() -> Self {
        Self {
            matcher: Matcher::default(),
            keypoints: DEFAULT_KEYPOINTS,
            max_keypoints: DEFAULT_MAX_KEYPOINTS,
            max_side: Some(DEFAULT_MAX_SIDE),
            feature_cache_bytes: DEFAULT_FEATURE_CACHE_BYTES,
            lighterglue: LighterGlueOptions::default(),
            matching: MatchOptions::default(),
            // 10 000 samples at most (PoseLib's default is 100 000): as accurate on the
            // validation scans, five times faster (docs/RESULTS.md, two-stage)
            ransac: RansacOptions { max_iterations: 10_000, ..RansacOptions::default() },
            prior_sigma_deg: 15.0,
            min_inliers: 30,
            required_inliers: 0,
            min_match_score: MIN_MATCH_SCORE,
            // LighterGlue's matches are trusted from `min_inliers` on: re-matching guided by
            // the CNN (and its preference for poses near the CNN's) only for weaker pairs;
            // at 100 the preference replaced right poses of 45-85 inliers by the CNN's on
            // the textured validation scan (benches/two_stage_validation.py --cli)
            guided_below: 30,
            guide_sigmas: 1.0,
            agree_sigmas: 2.0,
            min_focal_support: MIN_FOCAL_SUPPORT,
            prior_focal: PRIOR_FOCAL,
        }
    }
}

impl TwoStageOptions {
    /// The XFeat options features are detected with: the larger of the two keypoint counts.
    pub fn xfeat_options(&self) -> XFeatOptions {
        XFeatOptions::default()
            .with_top_k(self.keypoints.max(self.max_keypoints))
            .with_max_side(self.max_side)
    }

    /// How many images' features fit [`Self::feature_cache_bytes`] (at least 2): each holds
    /// up to `max(keypoints, max_keypoints)` keypoints of a descriptor, a position and a score.
    pub fn cached_images(&self) -> usize {
        let keypoints = self.keypoints.max(self.max_keypoints).max(1);
        let per_image = keypoints * (crate::features::DIM * 4 + 8 + 4);
        (self.feature_cache_bytes / per_image).max(2)
    }

    /// How much larger a stored-image pixel is than a pixel features were detected at, over
    /// the two images (their mean; 1 when neither is downscaled): the solver's inlier
    /// threshold is scaled by it.
    pub fn working_scale(&self, a: ImageSize, b: ImageSize) -> f64 {
        let scale = |size: ImageSize| {
            let long = f64::from(size.width.max(size.height));
            self.max_side.map_or(1.0, |m| (long / f64::from(m)).max(1.0))
        };
        0.5 * (scale(a) + scale(b))
    }

    /// Checks the options: `keypoints` at least 1 (`max_keypoints` below it means no second
    /// matching), the working resolution, the thresholds, the focal-length options and the
    /// matcher's options.
    pub fn check(&self) -> Result<(), FeatureError> {
        if self.keypoints == 0 {
            return Err(FeatureError::InvalidOption {
                name: "keypoints",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if let Some(m) = self.max_side
            && m < 32
        {
            return Err(FeatureError::InvalidOption {
                name: "max_side",
                value: f64::from(m),
                reason: "must be at least 32 pixels (XFeat's cell)",
            });
        }
        if !(0.0..=1.0).contains(&self.min_match_score) {
            return Err(FeatureError::InvalidOption {
                name: "min_match_score",
                value: self.min_match_score,
                reason: "must be a probability in [0, 1]",
            });
        }
        if !(self.min_focal_support > 0.0 && self.min_focal_support <= 1.0) {
            return Err(FeatureError::InvalidOption {
                name: "min_focal_support",
                value: self.min_focal_support,
                reason: "must be a share in (0, 1]",
            });
        }
        if !PRIOR_FOCAL_RANGE.contains(&self.prior_focal) {
            return Err(FeatureError::InvalidOption {
                name: "prior_focal",
                value: self.prior_focal,
                reason: "must be a multiple of the long side in [0.05, 50]",
            });
        }
        self.lighterglue.check()
    }
}

/// [`TwoStageOptions::min_match_score`]'s default: chosen on the synthetic validation scans,
/// textured and textureless (docs/RESULTS.md, two-stage).
pub const MIN_MATCH_SCORE: f64 = 0.4;

/// [`TwoStageOptions::min_focal_support`]'s default (docs/RESULTS.md, "Without intrinsics").
pub const MIN_FOCAL_SUPPORT: f64 = 0.9;

/// [`TwoStageOptions::prior_focal`]'s default: a 53-degree field of view across the long
/// side, between phone cameras and indoor datasets (0.75-0.9) and COLMAP's prior (1.2).
pub const PRIOR_FOCAL: f64 = 1.0;

/// The values [`TwoStageOptions::prior_focal`] may take, multiples of the long side.
pub const PRIOR_FOCAL_RANGE: std::ops::RangeInclusive<f64> = 0.05..=50.0;

/// The focal lengths tried without intrinsics, as multiples of the image's long side: fields
/// of view of 108 to 14 degrees across it, in steps of a factor of 1.41.
pub const FOCAL_HYPOTHESES: [f64; 7] = [0.5, 0.707, 1.0, 1.414, 2.0, 2.828, 4.0];

/// What the matches leave undetermined in a pose from matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoseDegeneracy {
    /// The matches determine the pose.
    None,
    /// A homography explains the inliers (a dominant plane) but they have parallax: the
    /// pose is still determined with intrinsics.
    Planar,
    /// The rotation alone explains the inliers (identical images, a pure rotation, a tiny
    /// baseline): the rotation is determined, the translation direction is not.
    PureRotation,
    /// Solved without intrinsics, and the matches support focal lengths a factor of two or
    /// more apart: the focal length, hence the rotation angle, was chosen, not measured.
    FocalUnknown,
    /// Too few inliers to check.
    NotChecked,
}

impl PoseDegeneracy {
    /// Every value, in [`Self::name`] order of the docs.
    pub const ALL: [Self; 5] =
        [Self::None, Self::Planar, Self::PureRotation, Self::FocalUnknown, Self::NotChecked];

    /// `none`, `planar`, `pure_rotation`, `focal_unknown` or `not_checked`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Planar => "planar",
            Self::PureRotation => "pure_rotation",
            Self::FocalUnknown => "focal_unknown",
            Self::NotChecked => "not_checked",
        }
    }

    fn of(solved: &Solved) -> Self {
        match solved.degeneracy {
            geometry::Degeneracy::PureRotation => Self::PureRotation,
            _ if solved.focal_ambiguous => Self::FocalUnknown,
            geometry::Degeneracy::Planar => Self::Planar,
            geometry::Degeneracy::None => Self::None,
            geometry::Degeneracy::NotChecked => Self::NotChecked,
        }
    }
}

/// The most confidence a pose whose translation the matches do not determine
/// ([`PoseDegeneracy::PureRotation`]) is given: its translation direction is arbitrary.
pub const UNDETERMINED_CONFIDENCE: f64 = 0.05;

/// One pair's estimate by `features` or `two-stage`.
#[derive(Debug, Clone, PartialEq)]
pub struct PairEstimate {
    /// The pose; `None` when the method found none.
    pub pose: Option<RelativePose>,
    /// Where it came from.
    pub source: EstimateSource,
    /// The probability that the pose is within 10 degrees ([`super::confidence`]).
    pub confidence: f64,
    /// The intrinsics used.
    pub intrinsics: IntrinsicsSource,
    /// Putative matches of the solved set.
    pub matches: usize,
    /// Inliers of the matches' pose (0 without one).
    pub inliers: usize,
    /// Whether the CNN-guided matches were used.
    pub guided: bool,
    /// LighterGlue's mean matching probability over those inliers (`None` for other matches
    /// and without a pose from matches).
    pub match_score: Option<f64>,
    /// What the matches leave undetermined (`None` for the CNN's pose).
    pub degeneracy: Option<PoseDegeneracy>,
    /// A pose from matches with the CNN's at hand (two-stage): the angle between their
    /// rotations, degrees.
    pub cnn_deg: Option<f64>,
    /// A pose from matches: its inliers' median rotation-compensated parallax, degrees.
    pub parallax_deg: Option<f64>,
    /// A pose from matches: the standard deviations of its rotation and translation
    /// direction, degrees ([`geometry::refine::pose_sigmas_deg`]).
    pub sigmas_deg: Option<(f64, f64)>,
}

impl PairEstimate {
    /// The CNN's pose where matching cannot run (an image below XFeat's 32-pixel cell).
    pub fn cnn_only(cnn: Option<&RelativePose>) -> Self {
        Self {
            pose: cnn.copied(),
            source: EstimateSource::Cnn,
            confidence: cnn_confidence(true),
            intrinsics: IntrinsicsSource::None,
            matches: 0,
            inliers: 0,
            guided: false,
            match_score: None,
            degeneracy: None,
            cnn_deg: None,
            parallax_deg: None,
            sigmas_deg: None,
        }
    }

    /// The estimate record of `pair` (inliers, source, confidence and intrinsics filled in).
    pub fn record(&self, method: &str, pair: &PairRecord, time_ms: f64) -> EstimateRecord {
        let mut r = EstimateRecord::new(method, pair, self.pose.as_ref(), time_ms);
        r.inliers = Some(self.inliers as u64);
        r.source = self.pose.map(|_| self.source.name().to_owned());
        r.confidence = self.pose.map(|_| self.confidence);
        r.intrinsics = Some(self.intrinsics.name().to_owned());
        r.degeneracy = self.pose.and(self.degeneracy).map(|d| d.name().to_owned());
        r.matches = Some(self.matches as u64);
        let from_matches = self.pose.is_some() && self.source == EstimateSource::Matches;
        r.match_score = self.match_score.filter(|_| from_matches);
        r.cnn_deg = self.pose.and(self.cnn_deg);
        r.parallax_deg = self.pose.and(self.parallax_deg);
        let sigmas = self.pose.and(self.sigmas_deg);
        r.rotation_sigma_deg = sigmas.map(|s| s.0);
        r.translation_sigma_deg = sigmas.map(|s| s.1);
        r
    }

    /// Why there is no pose (for the failed-pairs report): the matches' count and inliers.
    pub fn no_pose_reason(&self) -> String {
        let score = self.match_score.map_or(String::new(), |p| {
            format!(" at a mean LighterGlue probability of {p:.2} (--min-match-score)")
        });
        format!(
            "no pose: {} inliers among {} matches{score} (intrinsics {})",
            self.inliers,
            self.matches,
            self.intrinsics.name()
        )
    }
}

#[derive(Clone, Copy)]
struct Solved {
    pose: RelativePose,
    inliers: usize,
    matches: usize,
    intrinsics: Option<IntrinsicsSource>,
    /// The inliers' mean LighterGlue probability (`None` for matches scored otherwise).
    score: Option<f64>,
    /// What the solver's guard found.
    degeneracy: geometry::Degeneracy,
    /// Without intrinsics: the matches support focal lengths a factor of 2 or more apart.
    focal_ambiguous: bool,
    /// The inliers' median rotation-compensated parallax, degrees (`None` where the guard
    /// did not run).
    parallax_deg: Option<f64>,
    /// Standard deviations of the rotation and the translation direction, degrees
    /// ([`geometry::refine::pose_sigmas_deg`]).
    sigmas_deg: Option<(f64, f64)>,
}

impl Solved {
    /// Whether the matches' scores allow trusting this pose ([`TwoStageOptions::min_match_score`]).
    fn scored_well(&self, opts: &TwoStageOptions) -> bool {
        self.score.is_none_or(|s| s >= opts.min_match_score)
    }

    /// Whether this pose is kept rather than the CNN's (two-stage) or a failure (features).
    fn trusted(&self, opts: &TwoStageOptions) -> bool {
        self.inliers >= opts.min_inliers.max(opts.required_inliers) && self.scored_well(opts)
    }
}

/// The mean of `scores` over the inliers (0 without any).
fn inlier_mean(scores: &[f64], inliers: &[bool]) -> f64 {
    let (sum, n) = scores
        .iter()
        .zip(inliers)
        .filter(|(_, inlier)| **inlier)
        .fold((0.0, 0usize), |(s, n), (v, _)| (s + v, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

fn points(f: &Features, idx: impl Iterator<Item = usize>) -> Vec<Vector2<f64>> {
    idx.map(|i| Vector2::new(f64::from(f.keypoints[i][0]), f64::from(f.keypoints[i][1]))).collect()
}

fn centre(size: ImageSize) -> Vector2<f64> {
    Vector2::new((f64::from(size.width) - 1.0) / 2.0, (f64::from(size.height) - 1.0) / 2.0)
}

/// Solves the pose of a set of matches; `None` when the solver finds none. Without `k`: the
/// shared-focal solver and the calibrated solver at each of [`FOCAL_HYPOTHESES`]; of the
/// poses with [`TwoStageOptions::min_focal_support`] of the best one's inliers, the one whose
/// rotation is nearest the CNN's (`cnn`) when that is within one prior sigma of it, else the
/// one whose focal length is nearest [`TwoStageOptions::prior_focal`]. `probabilities`: the
/// matches' scores are LighterGlue's (the pose's [`Solved::score`] is then their inliers' mean).
#[allow(clippy::too_many_arguments)]
fn solve(
    fa: &Features,
    fb: &Features,
    matches: &[crate::features::Match],
    probabilities: bool,
    k: Option<&PairIntrinsics>,
    prior: Option<&PosePrior>,
    cnn: Option<&RelativePose>,
    opts: &TwoStageOptions,
) -> Option<Solved> {
    let x1 = points(fa, matches.iter().map(|m| m.a));
    let x2 = points(fb, matches.iter().map(|m| m.b));
    let scores: Vec<f64> = matches.iter().map(|m| f64::from(m.similarity)).collect();
    let n = matches.len();
    let score = |inliers: &[bool]| probabilities.then(|| inlier_mean(&scores, inliers));
    let ransac = RansacOptions {
        max_epipolar_error: opts.ransac.max_epipolar_error
            * opts.working_scale(fa.image_size, fb.image_size),
        ..opts.ransac
    };
    let calibrated = |k_a: &Matrix3<f64>, k_b: &Matrix3<f64>, source: Option<IntrinsicsSource>| {
        if n < 5 {
            return None;
        }
        let e = geometry::estimate_relative_pose(&x1, &x2, k_a, k_b, Some(&scores), prior, &ransac)
            .ok()?;
        (e.source != geometry::PoseSource::Prior).then(|| Solved {
            pose: e.pose,
            inliers: e.stats.num_inliers,
            matches: n,
            intrinsics: source,
            score: score(&e.inliers),
            degeneracy: e.degeneracy,
            focal_ambiguous: false,
            parallax_deg: (e.degeneracy != geometry::Degeneracy::NotChecked)
                .then_some(e.stats.median_parallax_deg)
                .filter(|p| p.is_finite()),
            sigmas_deg: Some((e.stats.rotation_sigma_deg, e.stats.translation_sigma_deg))
                .filter(|(r, t)| r.is_finite() && t.is_finite()),
        })
    };
    if let Some(k) = k {
        return calibrated(&k.k_a, &k.k_b, None);
    }
    if n < 7 {
        return None;
    }
    let (ca, cb) = (centre(fa.image_size), centre(fb.image_size));
    let long_side = f64::from(fa.image_size.width.max(fa.image_size.height));
    // (focal length / long side of image a, the pose)
    let mut candidates: Vec<(f64, Solved)> = Vec::new();
    if let Ok(e) =
        geometry::estimate_shared_focal_relative_pose(&x1, &x2, &ca, &cb, Some(&scores), &ransac)
    {
        let solved = Solved {
            pose: e.pose,
            inliers: e.stats.num_inliers,
            matches: n,
            intrinsics: Some(IntrinsicsSource::SharedFocal),
            score: score(&e.inliers),
            degeneracy: geometry::Degeneracy::NotChecked,
            focal_ambiguous: false,
            parallax_deg: None,
            sigmas_deg: None,
        };
        candidates.push((e.focal / long_side, solved));
    }
    for &ratio in &FOCAL_HYPOTHESES {
        let k = |size: ImageSize, c: Vector2<f64>| {
            let f = ratio * f64::from(size.width.max(size.height));
            Matrix3::new(f, 0.0, c.x, 0.0, f, c.y, 0.0, 0.0, 1.0)
        };
        let assumed = Some(IntrinsicsSource::PriorFocal);
        if let Some(s) = calibrated(&k(fa.image_size, ca), &k(fb.image_size, cb), assumed) {
            candidates.push((ratio, s));
        }
    }
    let support = candidates.iter().map(|(_, s)| s.inliers).max()?;
    let supported: Vec<(f64, Solved)> = candidates
        .into_iter()
        .filter(|(_, s)| s.inliers as f64 >= opts.min_focal_support * support as f64)
        .collect();
    // What every supported pose shares: a rotation-only fit at any of them leaves the
    // translation undetermined; focal lengths a factor of 2 apart leave the focal length open.
    let (lo, hi) = supported
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), (ratio, _)| (lo.min(*ratio), hi.max(*ratio)));
    let focal_ambiguous = hi >= 2.0 * lo;
    let rotation_only =
        supported.iter().any(|(_, s)| s.degeneracy == geometry::Degeneracy::PureRotation);
    // (the parallax, an angle, hardly depends on the focal length: the shared-focal pose,
    // which the guard does not check, takes that of a calibrated one)
    let some_parallax = supported.iter().find_map(|(_, s)| s.parallax_deg);
    let some_sigmas = supported.iter().find_map(|(_, s)| s.sigmas_deg);
    let supported: Vec<(f64, Solved)> = supported
        .into_iter()
        .map(|(ratio, s)| {
            let degeneracy =
                if rotation_only { geometry::Degeneracy::PureRotation } else { s.degeneracy };
            let parallax_deg = s.parallax_deg.or(some_parallax);
            let sigmas_deg = s.sigmas_deg.or(some_sigmas);
            (ratio, Solved { degeneracy, focal_ambiguous, parallax_deg, sigmas_deg, ..s })
        })
        .collect();
    let nearest = |key: &dyn Fn(&(f64, Solved)) -> f64| {
        supported.iter().map(|c| (key(c), c)).min_by(|a, b| a.0.total_cmp(&b.0))
    };
    // The CNN chooses when a supported pose agrees with it (within one prior sigma); a CNN
    // that agrees with none is off for this pair (an unseen scene) and has no say.
    if let Some(cnn) = cnn
        && let Some((angle, (_, s))) = nearest(&|(_, s)| rotation_angle_deg(&s.pose, cnn))
        && angle <= opts.prior_sigma_deg
    {
        return Some(Solved { intrinsics: s.intrinsics.map(|_| IntrinsicsSource::CnnFocal), ..*s });
    }
    // (labelled `shared_focal` or `prior_focal` as made above)
    nearest(&|(ratio, _)| (ratio / opts.prior_focal).ln().abs()).map(|(_, (_, s))| *s)
}

/// The angle between two poses' rotations, degrees.
fn rotation_angle_deg(a: &RelativePose, b: &RelativePose) -> f64 {
    a.rotation.angle_to(&b.rotation).to_degrees()
}

/// Matches restricted to pairs within `limit_rad` of the prior's epipolar planes.
fn guided_matches(
    fa: &Features,
    fb: &Features,
    k: &PairIntrinsics,
    prior: &PosePrior,
    limit_rad: f64,
    opts: &MatchOptions,
) -> Vec<crate::features::Match> {
    let (r, t) = (prior.r(), prior.t());
    let (ka, kb) = (k.k_a.try_inverse(), k.k_b.try_inverse());
    let (Some(ka), Some(kb)) = (ka, kb) else { return Vec::new() };
    let bearing = |kinv: &Matrix3<f64>, p: [f32; 2]| {
        (kinv * Vector3::new(f64::from(p[0]), f64::from(p[1]), 1.0)).normalize()
    };
    // epipolar plane normals of a's keypoints (zero at the epipole: any match allowed)
    let normals: Vec<Vector3<f64>> = fa
        .keypoints
        .iter()
        .map(|&p| {
            let n = t.cross(&(r * bearing(&ka, p)));
            if n.norm() < 1e-12 { Vector3::zeros() } else { n.normalize() }
        })
        .collect();
    let bearings: Vec<Vector3<f64>> = fb.keypoints.iter().map(|&p| bearing(&kb, p)).collect();
    let sin_limit = limit_rad.min(std::f64::consts::FRAC_PI_2).sin();
    let allow = |i: usize, j: usize| normals[i].dot(&bearings[j]).abs() <= sin_limit;
    match_descriptors(&fa.descriptors, &fb.descriptors, opts, Some(&allow))
}

/// The plain (unguided) matches of a pair by `opts.matcher`; `glue` is needed by
/// [`Matcher::LighterGlue`].
pub fn plain_matches(
    fa: &Features,
    fb: &Features,
    opts: &TwoStageOptions,
    glue: Option<&LighterGlue>,
) -> Result<Vec<crate::features::Match>, EstimateError> {
    match opts.matcher {
        Matcher::Mnn => {
            Ok(match_descriptors(&fa.descriptors, &fb.descriptors, &opts.matching, None))
        }
        Matcher::LighterGlue => {
            let glue = glue.ok_or(EstimateError::MissingModel { what: "LighterGlue" })?;
            glue.match_features(fa, fb, &opts.lighterglue).map_err(|e| match e {
                FeatureError::Model(m) => EstimateError::Model(m),
                other => EstimateError::Matching { source: Box::new(other) },
            })
        }
    }
}

/// The `features` (no `cnn`) or `two-stage` (with the CNN's pose) estimate of one pair;
/// `glue` is needed by [`Matcher::LighterGlue`] (`opts.matcher`).
pub fn estimate_pair(
    fa: &Features,
    fb: &Features,
    k: Option<&PairIntrinsics>,
    cnn: Option<&RelativePose>,
    opts: &TwoStageOptions,
    glue: Option<&LighterGlue>,
) -> Result<PairEstimate, EstimateError> {
    let prior = match (cnn, k) {
        (Some(p), Some(_)) => Some(PosePrior::new(*p, opts.prior_sigma_deg)),
        _ => None,
    };
    // Plain matching of the best `keypoints` solved without the prior first: where it is
    // strong the CNN is not needed (and a wrong CNN pose could only hurt). Their indices are
    // those of the full sets (keypoints are stored best first).
    let has_more = |f: &Features| f.len() > opts.keypoints;
    let mut plain = if has_more(fa) || has_more(fb) {
        plain_matches(&fa.top(opts.keypoints), &fb.top(opts.keypoints), opts, glue)?
    } else {
        plain_matches(fa, fb, opts, glue)?
    };
    let glued = opts.matcher == Matcher::LighterGlue;
    let mut best = solve(fa, fb, &plain, glued, k, None, cnn, opts);
    // Few inliers: matched again, then guided by the CNN. Unsure (LighterGlue's mean
    // probability over the inliers low: shading, repeated structure): matched again only;
    // the CNN's guide is not asked, since on shading its epipolar band gathers as many
    // consistent nearest neighbours as it is wide (the validation scans without texture).
    let few_inliers = |b: &Option<Solved>| b.as_ref().is_none_or(|b| b.inliers < opts.guided_below);
    let weak =
        |b: &Option<Solved>| few_inliers(b) || b.as_ref().is_some_and(|b| !b.scored_well(opts));
    // (scored well, inliers): of two poses of plain matches, the better
    let strength = |s: &Solved| (s.scored_well(opts), s.inliers);
    if weak(&best) && (has_more(fa) || has_more(fb)) {
        // Weak: every detected keypoint (up to `max_keypoints`) matched again.
        let more = plain_matches(fa, fb, opts, glue)?;
        let solved = solve(fa, fb, &more, glued, k, None, cnn, opts);
        if let Some(s) = solved
            && best.as_ref().is_none_or(|b| strength(&s) > strength(b))
        {
            best = Some(s);
            plain = more;
        }
    }
    let mut guided = false;
    if let (Some(prior), Some(k)) = (&prior, k)
        && few_inliers(&best)
    {
        // Weak: the same matches with the CNN prior, and matches guided by its epipolar
        // geometry; a pose whose rotation agrees with the CNN's (within `agree_sigmas`
        // sigmas) beats one that does not, then the most inliers wins.
        let limit = (opts.guide_sigmas * opts.prior_sigma_deg).to_radians();
        let matches = guided_matches(fa, fb, k, prior, limit, &opts.matching);
        let agrees = |s: &Solved| {
            rotation_angle_deg(&s.pose, &prior.pose) <= opts.agree_sigmas * opts.prior_sigma_deg
        };
        let candidates = [
            (best.take(), false),
            (solve(fa, fb, &plain, glued, Some(k), Some(prior), None, opts), false),
            (solve(fa, fb, &matches, false, Some(k), Some(prior), None, opts), true),
        ];
        // (scored well, agrees with the CNN, inliers): poses LighterGlue is unsure of last,
        // then agreeing poses first, then the most inliers
        let rank = |s: &Solved| (s.scored_well(opts), agrees(s), s.inliers);
        for (candidate, is_guided) in candidates {
            if let Some(c) = candidate
                && best.as_ref().is_none_or(|b| rank(&c) > rank(b))
            {
                best = Some(c);
                guided = is_guided;
            }
        }
    }
    let intrinsics = |b: Option<&Solved>| match (k, b.and_then(|b| b.intrinsics)) {
        (Some(k), _) => k.source,
        (None, Some(source)) => source,
        (None, None) => IntrinsicsSource::SharedFocal,
    };
    let from_matches = |b: &Solved| {
        let evidence = MatchEvidence {
            inliers: b.inliers,
            matches: b.matches,
            match_score: b.score,
            intrinsics: intrinsics(Some(b)),
            degeneracy: PoseDegeneracy::of(b),
            cnn_deg: cnn.map(|c| rotation_angle_deg(&b.pose, c)),
            parallax_deg: b.parallax_deg,
            sigmas_deg: b.sigmas_deg,
        };
        PairEstimate {
            pose: Some(b.pose),
            source: EstimateSource::Matches,
            confidence: evidence.confidence(),
            intrinsics: evidence.intrinsics,
            matches: b.matches,
            inliers: b.inliers,
            guided,
            match_score: b.score,
            degeneracy: Some(evidence.degeneracy),
            cnn_deg: evidence.cnn_deg,
            parallax_deg: evidence.parallax_deg,
            sigmas_deg: evidence.sigmas_deg,
        }
    };
    Ok(match best {
        Some(b) if b.trusted(opts) => from_matches(&b),
        // Without the CNN's pose to fall back on (features): the best pose found, however
        // weak, with its confidence, unless it has fewer inliers than asked for.
        Some(b) if cnn.is_none() && b.inliers >= opts.required_inliers => from_matches(&b),
        other => {
            let source = intrinsics(other.as_ref());
            let (matches, inliers, match_score) =
                other.map_or((plain.len(), 0, None), |b| (b.matches, b.inliers, b.score));
            PairEstimate {
                pose: cnn.copied(),
                source: EstimateSource::Cnn,
                confidence: cnn_confidence(k.is_none()),
                intrinsics: if cnn.is_some() { IntrinsicsSource::None } else { source },
                matches,
                inliers,
                guided,
                match_score,
                degeneracy: None,
                cnn_deg: None,
                parallax_deg: None,
                sigmas_deg: None,
            }
        }
    })
}

/// The networks a method runs, each needed by some methods only: the CNN (`cnn`,
/// `two-stage`), XFeat (`features`, `two-stage`) and LighterGlue (their
/// [`Matcher::LighterGlue`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct Networks<'a> {
    /// The Siamese CNN.
    pub cnn: Option<&'a Model>,
    /// XFeat keypoints and descriptors.
    pub xfeat: Option<&'a XFeat>,
    /// The LighterGlue matcher.
    pub glue: Option<&'a LighterGlue>,
}

/// How a `features` / `two-stage` pair list is run.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodOptions {
    /// The method.
    pub method: Method,
    /// The methods' options.
    pub two_stage: TwoStageOptions,
    /// How the images' intrinsics are found beyond the pair list ([`super::intrinsics`]).
    pub intrinsics: IntrinsicsOptions,
}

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
/// [`Matcher::LighterGlue`].
pub fn run_pair_list_method(
    nets: Networks<'_>,
    pairs: &[PairRecord],
    options: &PairListOptions,
    method: &MethodOptions,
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
        let at = |g: usize| local.get(&g).and_then(|&l| cache.get(l));
        let chunk: Vec<Outcome> = pairs[run.clone()]
            .par_iter()
            .zip(&jobs[run.clone()])
            .enumerate()
            .map(|(j, (pair, job))| {
                let i = run.start + j;
                let fail =
                    |reason: String| Box::new((FailedPair { pair: i, reason, error: true }, None));
                let Some(&(a, b)) = job.as_ref() else {
                    return Err(fail("no image path".to_owned()));
                };
                let features = |k: usize| match at(k) {
                    Some(CachedFeatures::Ready(f)) => Ok(f),
                    Some(CachedFeatures::Failed(e)) => Err(fail(e.clone())),
                    Some(CachedFeatures::TooSmall) | None => {
                        Err(fail(format!("{}: no features", images[k].display())))
                    }
                };
                let cnn = cnn_run.as_ref().and_then(|r| {
                    let rec = &r.records[i];
                    let (q, t) = (rec.q?, rec.t?);
                    RelativePose::from_raw(q, t).ok()
                });
                let too_small = |k: usize| matches!(at(k), Some(CachedFeatures::TooSmall));
                if too_small(a) || too_small(b) {
                    let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                    progress(Progress { done: n, total: pairs.len() });
                    return Ok(PairEstimate::cnn_only(cnn.as_ref()));
                }
                let (fa, fb) = (features(a)?, features(b)?);
                if options.cancel.is_cancelled() {
                    return Err(fail("cancelled".to_owned()));
                }
                let paths = (Some(images[a].as_path()), Some(images[b].as_path()));
                let e = estimate_detected_pair(pair, (fa, fb), paths, cnn.as_ref(), method, glue);
                let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                progress(Progress { done: n, total: pairs.len() });
                e.map_err(|e| {
                    Box::new((FailedPair { pair: i, reason: e.to_string(), error: true }, Some(e)))
                })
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
                records.push(e.record(&options.method, pair, per_pair_ms));
            }
            Err(failure) => match *failure {
                (_, Some(e)) if !options.keep_going => return Err(e),
                (failure, _) => {
                    failed_pairs.push(failure);
                    records.push(EstimateRecord::new(&options.method, pair, None, per_pair_ms));
                }
            },
        }
    }
    let image_failures: Vec<ImageFailure> = cnn_run.map(|r| r.image_failures).unwrap_or_default();
    let stats = RunStats { total_s, ..RunStats::default() };
    Ok(PairListRun { records, image_failures, pairs_without_images, failed_pairs, stats })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in [Method::Cnn, Method::Features, Method::TwoStage] {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        let err = "sift".parse::<Method>().unwrap_err();
        assert!(err.contains("cnn, features or two-stage"), "{err}");
    }

    /// Features of two 640x480 views of random points (f = 800, principal points at the
    /// centres, the same unit descriptor for both projections of a point, so that mutual
    /// nearest neighbours find every correspondence) for the pose (r, c2) of camera 2.
    fn two_views(r: nalgebra::Rotation3<f64>, c2: Vector3<f64>) -> (Features, Features) {
        let mut rng = crate::rng::Rng::new(7, 1);
        let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
        let size = ImageSize::new(640, 480);
        let empty = || Features {
            keypoints: Vec::new(),
            scores: Vec::new(),
            descriptors: Vec::new(),
            image_size: size,
        };
        let (mut fa, mut fb) = (empty(), empty());
        let inside = |p: Vector3<f64>| {
            let q = k * p;
            let (x, y) = (q.x / q.z, q.y / q.z);
            (p.z > 0.5 && (0.0..640.0).contains(&x) && (0.0..480.0).contains(&y))
                .then_some([x as f32, y as f32])
        };
        while fa.len() < 300 {
            let p = Vector3::new(rng.range(-2.0, 2.0), rng.range(-1.5, 1.5), rng.range(4.0, 7.0));
            let (Some(u1), Some(u2)) = (inside(p), inside(r * (p - c2))) else { continue };
            let mut d: Vec<f32> = (0..crate::features::DIM).map(|_| rng.normal() as f32).collect();
            crate::features::extract::l2_normalise(&mut d);
            for (f, u) in [(&mut fa, u1), (&mut fb, u2)] {
                f.keypoints.push(u);
                f.scores.push(1.0);
                f.descriptors.extend_from_slice(&d);
            }
        }
        (fa, fb)
    }

    fn errors(a: &RelativePose, b: &RelativePose) -> (f64, f64) {
        use crate::metrics::{rotation_error_deg, translation_angle_error_deg};
        let roe = rotation_error_deg(a.q_wxyz(), b.q_wxyz()).unwrap();
        (roe, translation_angle_error_deg(a.t(), b.t()).unwrap())
    }

    fn mnn() -> TwoStageOptions {
        TwoStageOptions { matcher: Matcher::Mnn, ..TwoStageOptions::default() }
    }

    #[test]
    fn without_intrinsics_a_general_pair_gets_its_focal_length_from_the_matches() {
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 0.35);
        let (fa, fb) = two_views(r, Vector3::new(0.8, 1.2, 0.3));
        let e = estimate_pair(&fa, &fb, None, None, &mnn(), None).unwrap();
        assert_eq!(
            (e.source, e.intrinsics),
            (EstimateSource::Matches, IntrinsicsSource::SharedFocal)
        );
        let pose = e.pose.unwrap();
        let truth = RelativePose::new(
            nalgebra::UnitQuaternion::from_rotation_matrix(&r),
            &-(r * Vector3::new(0.8, 1.2, 0.3)),
        )
        .unwrap();
        let (roe, rte) = errors(&pose, &truth);
        assert!(roe < 0.5 && rte < 1.0, "ROE {roe} RTE {rte}");
    }

    /// An orbit by `angle` radians about a point 5.5 ahead: the optical axes meet there, so
    /// the matches do not determine the focal length.
    fn fixating(angle: f64) -> (Features, Features, RelativePose) {
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), angle);
        let target = Vector3::new(0.0, 0.0, 5.5);
        let c2 = target - r.inverse() * target;
        let (fa, fb) = two_views(r, c2);
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
        (fa, fb, RelativePose::new(q, &-(r * c2)).unwrap())
    }

    #[test]
    fn without_intrinsics_a_fixating_pair_prefers_the_assumed_focal_length() {
        let (fa, fb, truth) = fixating(0.3);
        let e = estimate_pair(&fa, &fb, None, None, &mnn(), None).unwrap();
        assert_eq!(e.source, EstimateSource::Matches);
        assert!(
            matches!(e.intrinsics, IntrinsicsSource::PriorFocal | IntrinsicsSource::SharedFocal),
            "{:?}",
            e.intrinsics
        );
        // f = 800 assumed 640: the angles shrink a little, the direction holds
        let (roe, rte) = errors(&e.pose.unwrap(), &truth);
        assert!(roe < 8.0 && rte < 15.0, "ROE {roe} RTE {rte}");
        // with K known, the calibrated solver is exact
        let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
        let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
        let e = estimate_pair(&fa, &fb, Some(&known), None, &mnn(), None).unwrap();
        let (roe, rte) = errors(&e.pose.unwrap(), &truth);
        assert!(roe < 0.2 && rte < 0.5, "ROE {roe} RTE {rte}");
    }

    #[test]
    fn without_intrinsics_the_cnn_rotation_picks_among_the_supported_focal_lengths() {
        let (fa, fb, truth) = fixating(0.3);
        let turned = |deg: f64| {
            let off =
                nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), deg.to_radians());
            RelativePose::new(off * truth.rotation, &truth.direction).unwrap()
        };
        // a CNN pose 3 degrees off chooses a pose near the truth (f = 1.25 x the long side;
        // the hypotheses 1.0 and 1.414 are the nearest)
        let e = estimate_pair(&fa, &fb, None, Some(&turned(3.0)), &mnn(), None).unwrap();
        assert_eq!((e.source, e.intrinsics), (EstimateSource::Matches, IntrinsicsSource::CnnFocal));
        let (roe, rte) = errors(&e.pose.unwrap(), &truth);
        assert!(roe < 4.0 && rte < 10.0, "ROE {roe} RTE {rte}");
        // a CNN 40 degrees off agrees with no supported pose: it has no say, the estimate is
        // the one without a CNN
        let alone = estimate_pair(&fa, &fb, None, None, &mnn(), None).unwrap();
        let e = estimate_pair(&fa, &fb, None, Some(&turned(40.0)), &mnn(), None).unwrap();
        assert_ne!(e.intrinsics, IntrinsicsSource::CnnFocal);
        assert_eq!((e.pose, e.intrinsics), (alone.pose, alone.intrinsics));
    }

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
        let whole = run_pair_list_method(nets, &pairs, &list, &method, &|_| ()).unwrap();
        // two images at a time: five stretches, images detected again in each
        method.two_stage.feature_cache_bytes = 0;
        let runs = run_pair_list_method(nets, &pairs, &list, &method, &|_| ()).unwrap();
        for (a, b) in whole.records.iter().zip(&runs.records) {
            assert_eq!((&a.source, a.inliers, a.q), (&b.source, b.inliers, b.q));
        }
        assert_eq!(whole.records.len(), 5);
    }

    #[test]
    fn the_inlier_threshold_grows_with_the_working_resolution() {
        // the views at 8 times the size (5120x3840), keypoints off by up to 4 pixels there:
        // half a pixel where features are detected at 640
        let (mut fa, mut fb) = two_views(
            nalgebra::Rotation3::from_euler_angles(0.0, 0.1, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
        );
        let mut rng = crate::rng::Rng::new(11, 1);
        for f in [&mut fa, &mut fb] {
            f.image_size = ImageSize::new(5120, 3840);
            for p in &mut f.keypoints {
                for v in p.iter_mut() {
                    *v = *v * 8.0 + rng.range(-4.0, 4.0) as f32;
                }
            }
        }
        let m: Vec<_> =
            (0..fa.len()).map(|i| crate::features::Match { a: i, b: i, similarity: 0.9 }).collect();
        let k = Matrix3::new(6400.0, 0.0, 2559.5, 0.0, 6400.0, 1919.5, 0.0, 0.0, 1.0);
        let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
        let capped = TwoStageOptions { max_side: Some(640), ..TwoStageOptions::default() };
        assert!((capped.working_scale(fa.image_size, fb.image_size) - 8.0).abs() < 1e-12);
        let full = TwoStageOptions { max_side: None, ..capped };
        assert_eq!(full.working_scale(fa.image_size, fb.image_size), 1.0);
        // (an image below the cap is not scaled)
        assert_eq!(capped.working_scale(ImageSize::new(640, 480), ImageSize::new(320, 240)), 1.0);
        let inliers = |o: &TwoStageOptions| solve(&fa, &fb, &m, true, Some(&known), None, None, o);
        let (at_cap, at_full) =
            (inliers(&capped).unwrap().inliers, inliers(&full).map_or(0, |s| s.inliers));
        assert!(at_cap >= 290 && at_full < 200, "{at_cap} {at_full} of {}", m.len());
        let tiny = TwoStageOptions { max_side: Some(16), ..capped };
        assert!(tiny.check().unwrap_err().to_string().contains("max_side"));
    }

    #[test]
    fn lighterglue_poses_are_trusted_only_when_their_inliers_score_well() {
        assert!((inlier_mean(&[0.2, 0.9, 0.5], &[true, false, true]) - 0.35).abs() < 1e-12);
        assert_eq!(inlier_mean(&[0.7], &[false]), 0.0);
        let (fa, fb) = two_views(nalgebra::Rotation3::identity(), Vector3::new(1.0, 0.0, 0.0));
        let m: Vec<_> =
            (0..fa.len()).map(|i| crate::features::Match { a: i, b: i, similarity: 0.3 }).collect();
        let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
        let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
        let opts = TwoStageOptions::default();
        let as_glue = solve(&fa, &fb, &m, true, Some(&known), None, None, &opts).unwrap();
        assert_eq!(as_glue.inliers, fa.len());
        assert!((as_glue.score.unwrap() - 0.3).abs() < 1e-6);
        // 300 inliers at probability 0.3: not trusted; as cosine scores (mnn): trusted
        assert!(!as_glue.scored_well(&opts) && !as_glue.trusted(&opts));
        let as_mnn = solve(&fa, &fb, &m, false, Some(&known), None, None, &opts).unwrap();
        assert!(as_mnn.score.is_none() && as_mnn.trusted(&opts));
        let off = TwoStageOptions { min_match_score: 0.0, ..opts };
        assert!(as_glue.trusted(&off));
        let bad = TwoStageOptions { min_match_score: 1.5, ..opts };
        assert!(bad.check().unwrap_err().to_string().contains("min_match_score"));
    }

    #[test]
    fn keypoints_must_be_positive() {
        let bad = TwoStageOptions { keypoints: 0, ..TwoStageOptions::default() };
        assert!(bad.check().unwrap_err().to_string().contains("keypoints"));
        let d = TwoStageOptions::default();
        assert_eq!(d.xfeat_options().top_k, DEFAULT_MAX_KEYPOINTS);
        let one_pass = TwoStageOptions { max_keypoints: 0, ..d };
        assert_eq!(one_pass.xfeat_options().top_k, DEFAULT_KEYPOINTS);
    }

    #[test]
    fn matcher_names_round_trip() {
        for m in [Matcher::Mnn, Matcher::LighterGlue] {
            assert_eq!(m.name().parse::<Matcher>().unwrap(), m);
        }
        assert_eq!(TwoStageOptions::default().matcher, Matcher::LighterGlue);
        assert!("sift".parse::<Matcher>().unwrap_err().contains("mnn or lighterglue"));
    }
}
