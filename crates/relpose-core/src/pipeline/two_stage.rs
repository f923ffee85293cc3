//! One pair by `features` (XFeat matches and the robust solver of [`crate::geometry`]) or
//! `two-stage` (the CNN's pose first, then matches refined with it as the prior); the
//! methods and their options are [`super::config`], many pairs [`super::engine`].
//!
//! Two-stage, per pair: (1) the CNN pose (the Siamese cache); (2) XFeat features of each
//! image, once per run (up to [`super::config::DEFAULT_MAX_KEYPOINTS`] each); (3) plain matching
//! ([`Matcher`]: LighterGlue by default, or mutual nearest neighbours) of the best
//! [`super::config::DEFAULT_KEYPOINTS`] solved by LO-RANSAC; when that pose is weak (fewer than
//! [`TwoStageOptions::guided_below`] inliers, or LighterGlue's mean probability over them
//! below [`TwoStageOptions::min_match_score`]), all keypoints matched again; when it still
//! has fewer than `guided_below` inliers, (4) the same matches solved with the CNN pose as
//! the [`PosePrior`], and mutual-nearest-neighbour matches restricted to candidates near the
//! CNN's epipolar geometry (a band of [`TwoStageOptions::guide_sigmas`] prior sigmas) solved
//! with it too; (5) one decision: of these poses, the one the fitted model of
//! [`super::confidence`] gives the best odds of being within 10 degrees; it is kept unless it
//! is weak and the CNN's pose has the better odds (`features`, without a CNN: the best pose
//! of the matches); never a pose from matches with fewer than
//! [`TwoStageOptions::required_inliers`]. Each estimate says where it came from
//! ([`EstimateSource`]), how sure it is (`confidence`) and which intrinsics it used
//! ([`IntrinsicsSource`]).

use std::sync::Arc;

use nalgebra::{Matrix3, Vector2, Vector3};

use super::EstimateError;
use super::confidence::{MatchEvidence, cnn_confidence};
use super::config::{EstimateSource, FOCAL_HYPOTHESES, Matcher, TwoStageOptions};
use super::correspondences::{Correspondences, Estimate};
pub use super::intrinsics::{IntrinsicsSource, PairIntrinsics};
use crate::camera::ImageSize;
use crate::features::{FeatureError, Features, LighterGlue, MatchOptions, match_descriptors};
use crate::geometry::{self, PosePrior, RansacOptions};
use crate::pose::{PoseDegeneracy, RelativePose};
use crate::records::{EstimateRecord, PairRecord};

/// What the matches of `solved` leave undetermined.
fn degeneracy_of(solved: &Solved) -> PoseDegeneracy {
    match solved.degeneracy {
        geometry::Degeneracy::PureRotation => PoseDegeneracy::PureRotation,
        _ if solved.focal_ambiguous => PoseDegeneracy::FocalUnknown,
        geometry::Degeneracy::Planar => PoseDegeneracy::Planar,
        geometry::Degeneracy::None => PoseDegeneracy::None,
        geometry::Degeneracy::NotChecked => PoseDegeneracy::NotChecked,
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
    /// A pose from matches: the matches it was solved on, its inlier mask and the K used.
    pub correspondences: Option<Correspondences>,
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
            correspondences: None,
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
        let k = self.correspondences.as_ref().filter(|_| from_matches).map(|c| c.k);
        r.k_a = k.map(|k| crate::pairs::row_major(&k[0]));
        r.k_b = k.map(|k| crate::pairs::row_major(&k[1]));
        r
    }

    /// The typed estimate of `pair`: [`PairEstimate::record`] and the correspondences of a
    /// pose from matches.
    pub fn into_estimate(self, method: &str, pair: &PairRecord, time_ms: f64) -> Estimate {
        let record = self.record(method, pair, time_ms);
        let from_matches = self.pose.is_some() && self.source == EstimateSource::Matches;
        Estimate {
            pose: self.pose,
            record,
            correspondences: self.correspondences.filter(|_| from_matches),
        }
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

/// The matches a pose was solved on (shared by every candidate of one solve), its inlier
/// mask and the K it used: made into [`Correspondences`] for the pose that is kept only.
#[derive(Clone)]
struct Fit {
    points: Arc<[[f64; 4]]>,
    scores: Arc<[f32]>,
    inliers: Vec<bool>,
    k: [Matrix3<f64>; 2],
}

impl Fit {
    fn correspondences(&self) -> Correspondences {
        Correspondences {
            points: self.points.to_vec(),
            scores: self.scores.to_vec(),
            inliers: self.inliers.clone(),
            k: self.k,
        }
    }
}

#[derive(Clone)]
struct Solved {
    pose: RelativePose,
    /// The matches it was solved on, its inlier mask and the K it used.
    fit: Fit,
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

    /// Whether this pose is kept rather than the CNN's whatever their odds: enough inliers
    /// ([`TwoStageOptions::guided_below`]), scored well.
    fn strong(&self, opts: &TwoStageOptions) -> bool {
        self.inliers >= opts.guided_below && self.scored_well(opts)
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
/// shared-focal solver, and the calibrated solver at each of [`FOCAL_HYPOTHESES`] with
/// [`SCREENING_ITERATIONS`] samples; of the poses with [`TwoStageOptions::min_focal_support`]
/// of the best one's inliers, the one whose rotation is nearest the CNN's (`cnn`) when that is
/// within one prior sigma of it, else the one whose focal length is nearest
/// [`TwoStageOptions::prior_focal`], solved again with all the options' samples.
/// `probabilities`: the matches' scores are LighterGlue's (the pose's [`Solved::score`] is then
/// their inliers' mean).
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
    let pixels: Arc<[[f64; 4]]> = x1.iter().zip(&x2).map(|(a, b)| [a.x, a.y, b.x, b.y]).collect();
    let similarities: Arc<[f32]> = matches.iter().map(|m| m.similarity).collect();
    let fit = |inliers: Vec<bool>, k_a: &Matrix3<f64>, k_b: &Matrix3<f64>| Fit {
        points: Arc::clone(&pixels),
        scores: Arc::clone(&similarities),
        inliers,
        k: [*k_a, *k_b],
    };
    let ransac = RansacOptions {
        max_epipolar_error: opts.ransac.max_epipolar_error
            * opts.working_scale(fa.image_size, fb.image_size),
        ..opts.ransac
    };
    let calibrated = |k_a: &Matrix3<f64>,
                      k_b: &Matrix3<f64>,
                      source: Option<IntrinsicsSource>,
                      ransac: &RansacOptions| {
        if n < 5 {
            return None;
        }
        let e = geometry::estimate_relative_pose(&x1, &x2, k_a, k_b, Some(&scores), prior, ransac)
            .ok()?;
        (e.source != geometry::PoseSource::Prior).then(|| Solved {
            pose: e.pose,
            score: score(&e.inliers),
            fit: fit(e.inliers, k_a, k_b),
            inliers: e.stats.num_inliers,
            matches: n,
            intrinsics: source,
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
        return calibrated(&k.k_a, &k.k_b, None, &ransac);
    }
    if n < 7 {
        return None;
    }
    let (ca, cb) = (centre(fa.image_size), centre(fb.image_size));
    let long_side = f64::from(fa.image_size.width.max(fa.image_size.height));
    // (focal length / long side of image a, the pose)
    let mut candidates: Vec<(f64, Solved)> = Vec::new();
    let (lowest, highest) = crate::camera::PLAUSIBLE_FOCAL_RANGE;
    if let Ok(e) =
        geometry::estimate_shared_focal_relative_pose(&x1, &x2, &ca, &cb, Some(&scores), &ransac)
        && (lowest..=highest).contains(&(e.focal / long_side))
    {
        let k = |c: Vector2<f64>| Matrix3::new(e.focal, 0.0, c.x, 0.0, e.focal, c.y, 0.0, 0.0, 1.0);
        let solved = Solved {
            pose: e.pose,
            score: score(&e.inliers),
            fit: fit(e.inliers, &k(ca), &k(cb)),
            inliers: e.stats.num_inliers,
            matches: n,
            intrinsics: Some(IntrinsicsSource::SharedFocal),
            degeneracy: geometry::Degeneracy::NotChecked,
            focal_ambiguous: false,
            parallax_deg: None,
            sigmas_deg: None,
        };
        candidates.push((e.focal / long_side, solved));
    }
    let k_at = |ratio: f64, size: ImageSize, c: Vector2<f64>| {
        let f = ratio * f64::from(size.width.max(size.height));
        Matrix3::new(f, 0.0, c.x, 0.0, f, c.y, 0.0, 0.0, 1.0)
    };
    // Each focal length is screened with fewer samples; the one chosen is solved in full below.
    let screening = RansacOptions {
        min_iterations: opts.ransac.min_iterations.min(SCREENING_ITERATIONS),
        max_iterations: opts.ransac.max_iterations.min(opts.ransac.min_iterations),
        ..ransac
    };
    for &ratio in &FOCAL_HYPOTHESES {
        let assumed = Some(IntrinsicsSource::PriorFocal);
        let (k_a, k_b) = (k_at(ratio, fa.image_size, ca), k_at(ratio, fb.image_size, cb));
        if let Some(s) = calibrated(&k_a, &k_b, assumed, &screening) {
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
    let shared = |s: Solved| {
        let degeneracy =
            if rotation_only { geometry::Degeneracy::PureRotation } else { s.degeneracy };
        let parallax_deg = s.parallax_deg.or(some_parallax);
        let sigmas_deg = s.sigmas_deg.or(some_sigmas);
        Solved { degeneracy, focal_ambiguous, parallax_deg, sigmas_deg, ..s }
    };
    let supported: Vec<(f64, Solved)> =
        supported.into_iter().map(|(ratio, s)| (ratio, shared(s))).collect();
    let nearest = |key: &dyn Fn(&(f64, Solved)) -> f64| {
        supported.iter().map(|c| (key(c), c)).min_by(|a, b| a.0.total_cmp(&b.0))
    };
    // The CNN chooses when a supported pose agrees with it (within one prior sigma); a CNN
    // that agrees with none is off for this pair (an unseen scene) and has no say.
    let (ratio, chosen) = match cnn
        .and_then(|cnn| nearest(&|(_, s)| rotation_angle_deg(&s.pose, cnn)))
        .filter(|(angle, _)| *angle <= opts.prior_sigma_deg)
    {
        Some((_, (ratio, s))) => {
            let intrinsics = s.intrinsics.map(|_| IntrinsicsSource::CnnFocal);
            (*ratio, Solved { intrinsics, ..s.clone() })
        }
        // (labelled `shared_focal` or `prior_focal` as made above)
        None => nearest(&|(ratio, _)| (ratio / opts.prior_focal).ln().abs())
            .map(|(_, (ratio, s))| (*ratio, s.clone()))?,
    };
    if chosen.intrinsics == Some(IntrinsicsSource::SharedFocal) {
        return Some(chosen); // solved in full already
    }
    // The chosen focal length solved with every sample of the options; what the screening
    // found of all focal lengths (a rotation only, the focal length open) stays.
    let (k_a, k_b) = (k_at(ratio, fa.image_size, ca), k_at(ratio, fb.image_size, cb));
    let full = calibrated(&k_a, &k_b, chosen.intrinsics, &ransac).map_or(chosen, shared);
    Some(full)
}

/// The fewest samples each focal length is screened with where the intrinsics are not known
/// (the default options' [`RansacOptions::min_iterations`] is 1000, PoseLib's): the adaptive
/// count, capped at that minimum, decides beyond it.
const SCREENING_ITERATIONS: usize = 100;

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
    let intrinsics = |b: Option<&Solved>| match (k, b.and_then(|b| b.intrinsics)) {
        (Some(k), _) => k.source,
        (None, Some(source)) => source,
        (None, None) => IntrinsicsSource::SharedFocal,
    };
    let evidence = |b: &Solved| MatchEvidence {
        inliers: b.inliers,
        matches: b.matches,
        match_score: b.score,
        intrinsics: intrinsics(Some(b)),
        degeneracy: degeneracy_of(b),
        cnn_deg: cnn.map(|c| rotation_angle_deg(&b.pose, c)),
        parallax_deg: b.parallax_deg,
        sigmas_deg: b.sigmas_deg,
    };
    // One decision: of every pose the matches give with the inliers asked for, the one the
    // fitted model ([`super::confidence`]) gives the best odds of being within 10 degrees.
    let odds = |b: &Option<Solved>| match b {
        Some(b) if b.inliers >= opts.required_inliers => evidence(b).confidence(),
        _ => f64::NEG_INFINITY,
    };
    let mut best = solve(fa, fb, &plain, glued, k, None, cnn, opts);
    // Few inliers: matched again, then guided by the CNN. Unsure (LighterGlue's mean
    // probability over the inliers low: shading, repeated structure): matched again only;
    // the CNN's guide is not asked, since on shading its epipolar band gathers as many
    // consistent nearest neighbours as it is wide (the validation scans without texture).
    let few_inliers = |b: &Option<Solved>| b.as_ref().is_none_or(|b| b.inliers < opts.guided_below);
    let weak =
        |b: &Option<Solved>| few_inliers(b) || b.as_ref().is_some_and(|b| !b.scored_well(opts));
    if weak(&best) && (has_more(fa) || has_more(fb)) {
        // Weak: every detected keypoint (up to `max_keypoints`) matched again.
        let more = plain_matches(fa, fb, opts, glue)?;
        let solved = solve(fa, fb, &more, glued, k, None, cnn, opts);
        if odds(&solved) > odds(&best) {
            best = solved;
            plain = more;
        }
    }
    let mut guided = false;
    if let (Some(prior), Some(k)) = (&prior, k)
        && few_inliers(&best)
    {
        // Weak: the same matches with the CNN prior, and matches guided by its epipolar
        // geometry, compete with the plain pose.
        let limit = (opts.guide_sigmas * opts.prior_sigma_deg).to_radians();
        let matches = guided_matches(fa, fb, k, prior, limit, &opts.matching);
        let candidates = [
            (solve(fa, fb, &plain, glued, Some(k), Some(prior), None, opts), false),
            (solve(fa, fb, &matches, false, Some(k), Some(prior), None, opts), true),
        ];
        for (candidate, is_guided) in candidates {
            if odds(&candidate) > odds(&best) {
                best = candidate;
                guided = is_guided;
            }
        }
    }
    let from_matches = |b: &Solved| {
        let evidence = evidence(b);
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
            correspondences: Some(b.fit.correspondences()),
        }
    };
    // The CNN's pose (two-stage) competes with a weak pose only: its odds are fitted on the
    // pairs whose matches were weak, and elsewhere a pose from matches at low odds is still
    // far nearer than the CNN's (docs/RESULTS.md, confidence). Without it (features), the
    // best pose found, however weak. Either way with its confidence, unless it has fewer
    // inliers than asked for.
    let (best_odds, cnn_odds) = (odds(&best), cnn_confidence(k.is_none()));
    let kept = best_odds > f64::NEG_INFINITY
        && (cnn.is_none() || best.as_ref().is_some_and(|b| b.strong(opts)) || best_odds > cnn_odds);
    Ok(match best {
        Some(b) if kept => from_matches(&b),
        other => {
            let source = intrinsics(other.as_ref());
            let (matches, inliers, match_score) =
                other.map_or((plain.len(), 0, None), |b| (b.matches, b.inliers, b.score));
            PairEstimate {
                pose: cnn.copied(),
                source: EstimateSource::Cnn,
                confidence: cnn_odds,
                intrinsics: if cnn.is_some() { IntrinsicsSource::None } else { source },
                matches,
                inliers,
                guided,
                match_score,
                degeneracy: None,
                cnn_deg: None,
                parallax_deg: None,
                sigmas_deg: None,
                correspondences: None,
            }
        }
    })
}

#[cfg(test)]
mod tests;
