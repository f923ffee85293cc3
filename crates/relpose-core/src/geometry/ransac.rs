//! Robust relative pose in the manner of PoseLib's `estimate_relative_pose`: LO-RANSAC
//! (Chum et al. 2003) with MSAC scoring of the truncated Sampson error in pixels, local
//! optimisation of each new best hypothesis, adaptive stopping, PROSAC ordering (Chum and
//! Matas 2005) when matches carry a score, a seed for determinism, and a final robust
//! refinement on the inliers. An optional [`PosePrior`] filters, penalises and, when too
//! few matches remain, becomes the starting point.
//!
//! Both estimators run the one LO-RANSAC loop of `lo` (sampling, minimal models, local
//! optimisation, adaptive stopping) with their problem as a parameter (`solvers`: five-point
//! calibrated, seven-point shared focal), as PoseLib's `ransac<Solver>`.

use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};

use super::essential::{self, essential_from_pose};
use super::homography::{self, transfer_error_sq};
use super::prior::PosePrior;
use super::refine::{self, RefineOptions, RefineStats, RobustLoss};
use super::{Correspondences, PixelScale, SolveError, check_points, to_relative_pose};
use crate::RelativePose;
use crate::rng::Rng;

/// Options of the robust estimators (defaults follow PoseLib's `RansacOptions`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacOptions {
    /// Inlier threshold on the Sampson error, pixels.
    pub max_epipolar_error: f64,
    /// At most this many samples.
    pub max_iterations: usize,
    /// At least this many samples.
    pub min_iterations: usize,
    /// Wanted probability of drawing one all-inlier sample.
    pub success_probability: f64,
    /// The adaptive sample count is multiplied by this (PoseLib's `dyn_num_trials_mult`).
    pub iterations_multiplier: f64,
    /// Seed of the sampler (same seed, same input: same result).
    pub seed: u64,
    /// Locally optimise each new best hypothesis.
    pub local_optimisation: bool,
    /// Levenberg-Marquardt iterations of one local optimisation.
    pub lo_iterations: usize,
    /// Use PROSAC ordering when scores are given.
    pub progressive_sampling: bool,
    /// Refine the best model on its inliers at the end.
    pub final_refinement: bool,
    /// The final refinement's options (loss scale in pixels).
    pub refine: RefineOptions,
    /// Run the homography / pure-rotation guard on the result.
    pub check_degeneracy: bool,
    /// With a prior: fewer RANSAC inliers than this and the prior is refined instead.
    pub min_inliers: usize,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            max_epipolar_error: 1.0,
            max_iterations: 100_000,
            min_iterations: 1000,
            success_probability: 0.9999,
            iterations_multiplier: 3.0,
            seed: 0,
            local_optimisation: true,
            lo_iterations: 25,
            progressive_sampling: true,
            final_refinement: true,
            refine: RefineOptions::default(),
            check_degeneracy: true,
            min_inliers: 5,
        }
    }
}

impl RansacOptions {
    fn check(&self) -> Result<(), SolveError> {
        let bad = |name, value: f64, reason| Err(SolveError::InvalidOption { name, value, reason });
        if !(self.max_epipolar_error > 0.0) || !self.max_epipolar_error.is_finite() {
            return bad(
                "max_epipolar_error",
                self.max_epipolar_error,
                "must be a positive number of pixels",
            );
        }
        if !(self.success_probability > 0.0 && self.success_probability < 1.0) {
            return bad("success_probability", self.success_probability, "must be in (0, 1)");
        }
        if !(self.iterations_multiplier > 0.0) || !self.iterations_multiplier.is_finite() {
            return bad("iterations_multiplier", self.iterations_multiplier, "must be positive");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, "must be at least 1");
        }
        Ok(())
    }
}

/// How far, in inlier thresholds, a match may lie from where the best rotation alone puts it
/// and still count as explained by that rotation (the guard's [`Degeneracy::PureRotation`]):
/// the transfer error is two-dimensional and carries the keypoint noise of both images, where
/// the inlier threshold bounds a one-dimensional epipolar distance, so the rotation-only test
/// at one threshold missed pure rotations above about 0.3 px of noise.
pub const ROTATION_ONLY_TOLERANCE: f64 = 3.0;

/// What the homography guard concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degeneracy {
    /// The inliers need the epipolar geometry: the pose is well determined.
    None,
    /// A homography explains the inliers but they have parallax: a dominant plane. The
    /// five-point pose is still valid (it has no planar degeneracy).
    Planar,
    /// The rotation alone explains the inliers: a pure rotation or a tiny baseline; the
    /// translation direction is not determined by the matches.
    PureRotation,
    /// The guard did not run (disabled or too few inliers).
    NotChecked,
}

impl Degeneracy {
    /// A short name ("none", "planar", "pure_rotation", "not_checked").
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Planar => "planar",
            Self::PureRotation => "pure_rotation",
            Self::NotChecked => "not_checked",
        }
    }
}

/// Where the returned pose came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// RANSAC (and refinement) on the matches.
    Ransac,
    /// Too few matches for RANSAC: the prior refined on the matches it kept.
    PriorRefined,
    /// No match was usable: the prior itself.
    Prior,
}

impl PoseSource {
    /// A short name ("ransac", "prior_refined", "prior").
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ransac => "ransac",
            Self::PriorRefined => "prior_refined",
            Self::Prior => "prior",
        }
    }
}

/// Statistics of one robust estimation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacStats {
    /// Samples drawn.
    pub iterations: usize,
    /// Inliers of the returned pose (all correspondences, threshold `max_epipolar_error`).
    pub num_inliers: usize,
    /// `num_inliers` over the number of correspondences.
    pub inlier_ratio: f64,
    /// Local optimisations plus final refinements run.
    pub refinements: usize,
    /// MSAC score of the returned pose (pixels squared, prior penalty included).
    pub model_score: f64,
    /// Wall time, seconds.
    pub time_s: f64,
    /// Correspondences given.
    pub num_correspondences: usize,
    /// Correspondences left after the prior's filter (all without a prior).
    pub num_after_prior_filter: usize,
    /// The final refinement.
    pub refine: RefineStats,
    /// Share of inliers a homography explains (NaN when not checked).
    pub homography_inlier_ratio: f64,
    /// Share of inliers the rotation alone explains (NaN when not checked).
    pub rotation_only_ratio: f64,
    /// Median rotation-compensated parallax of the inliers, degrees (NaN when not checked).
    pub median_parallax_deg: f64,
    /// Standard deviation of the rotation along its worst-determined axis, degrees, from the
    /// inliers' Gauss-Newton covariance (NaN when not computed).
    pub rotation_sigma_deg: f64,
    /// The same for the translation direction: large where the matches barely constrain it.
    pub translation_sigma_deg: f64,
}

impl RansacStats {
    fn new(n: usize) -> Self {
        Self {
            iterations: 0,
            num_inliers: 0,
            inlier_ratio: 0.0,
            refinements: 0,
            model_score: f64::INFINITY,
            time_s: 0.0,
            num_correspondences: n,
            num_after_prior_filter: n,
            refine: RefineStats::default(),
            homography_inlier_ratio: f64::NAN,
            rotation_only_ratio: f64::NAN,
            median_parallax_deg: f64::NAN,
            rotation_sigma_deg: f64::NAN,
            translation_sigma_deg: f64::NAN,
        }
    }
}

/// The result of [`estimate_relative_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoseEstimate {
    /// The relative pose (camera 1 to camera 2, unit t).
    pub pose: RelativePose,
    /// Whether each correspondence is an inlier of `pose`.
    pub inliers: Vec<bool>,
    /// Statistics.
    pub stats: RansacStats,
    /// What the homography guard found.
    pub degeneracy: Degeneracy,
    /// Where the pose came from.
    pub source: PoseSource,
}

/// The result of [`estimate_shared_focal_relative_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct FocalPoseEstimate {
    /// The relative pose (camera 1 to camera 2, unit t).
    pub pose: RelativePose,
    /// The shared focal length, pixels.
    pub focal: f64,
    /// Whether each correspondence is an inlier.
    pub inliers: Vec<bool>,
    /// Statistics.
    pub stats: RansacStats,
}

/// Draws minimal samples: uniformly, or PROSAC-style from a growing prefix of the matches
/// sorted by decreasing score.
struct Sampler {
    rng: Rng,
    n: usize,
    m: usize,
    order: Option<Vec<usize>>,
    t: usize,
    subset: usize,
    t_n: f64,
    t_n_prime: f64,
}

impl Sampler {
    fn new(seed: u64, n: usize, m: usize, scores: Option<&[f64]>) -> Self {
        let order = scores.map(|s| {
            let mut o: Vec<usize> = (0..n).collect();
            o.sort_by(|&a, &b| s[b].total_cmp(&s[a]).then(a.cmp(&b)));
            o
        });
        // T_N = 200000 samples for the whole set; T_m for the first m.
        let mut t_n = 200_000.0;
        for i in 0..m {
            t_n *= (m - i) as f64 / (n - i) as f64;
        }
        Self { rng: Rng::new(seed, 0x5a4d), n, m, order, t: 0, subset: m, t_n, t_n_prime: 1.0 }
    }

    fn distinct_below(&mut self, limit: usize, out: &mut [usize], start: usize) {
        let mut k = start;
        while k < out.len() {
            let c = self.rng.below(limit);
            if !out[..k].contains(&c) {
                out[k] = c;
                k += 1;
            }
        }
    }

    fn sample(&mut self, out: &mut [usize]) {
        debug_assert_eq!(out.len(), self.m);
        if self.order.is_none() {
            self.distinct_below(self.n, out, 0);
            return;
        }
        self.t += 1;
        while (self.t as f64) > self.t_n_prime && self.subset < self.n {
            let next = self.t_n * (self.subset + 1) as f64 / (self.subset + 1 - self.m) as f64;
            self.t_n_prime += (next - self.t_n).ceil().max(1.0);
            self.t_n = next;
            self.subset += 1;
        }
        if self.t_n_prime < self.t as f64 || self.subset >= self.n {
            self.distinct_below(self.subset, out, 0);
        } else {
            out[0] = self.subset - 1;
            // The rest from the first subset - 1.
            let mut k = 1;
            while k < out.len() {
                let c = self.rng.below(self.subset - 1);
                if !out[..k].contains(&c) {
                    out[k] = c;
                    k += 1;
                }
            }
        }
        if let Some(o) = &self.order {
            for v in out.iter_mut() {
                *v = o[*v];
            }
        }
    }
}

/// The pose whose cheirality an inlier must satisfy: a match within the threshold that
/// triangulates behind either camera is scored as an outlier (as PoseLib does). Without it
/// (fundamental matrices) only the epipolar error counts.
type Cheirality<'a> = Option<(&'a Matrix3<f64>, &'a Vector3<f64>)>;

/// Matches as the scorer reads them: pixel coordinates (`z = 1`) for the Sampson error
/// under a fundamental matrix, and normalised image points for the cheirality of a pose.
#[derive(Clone, Copy)]
struct Matches<'a> {
    px1: &'a [Vector3<f64>],
    px2: &'a [Vector3<f64>],
    y1: &'a [Vector3<f64>],
    y2: &'a [Vector3<f64>],
}

/// The squared Sampson error, in pixels, of `b^T F a = 0` for pixel points with `z = 1`
/// (the same value as [`super::sampson_sq`] on normalised points, in fewer operations).
#[inline]
fn sampson_px(f: &Matrix3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let g0 = f.m11 * a.x + f.m12 * a.y + f.m13;
    let g1 = f.m21 * a.x + f.m22 * a.y + f.m23;
    let g2 = f.m31 * a.x + f.m32 * a.y + f.m33;
    let h0 = f.m11 * b.x + f.m21 * b.y + f.m31;
    let h1 = f.m12 * b.x + f.m22 * b.y + f.m32;
    let c = b.x * g0 + b.y * g1 + g2;
    let d = g0 * g0 + g1 * g1 + h0 * h0 + h1 * h1;
    if d > 0.0 { c * c / d } else { 0.0 }
}

/// Whether match `i` with squared error `r2` counts as an inlier.
#[inline]
fn is_inlier(r2: f64, tau2: f64, pose: Cheirality<'_>, m: &Matches<'_>, i: usize) -> bool {
    r2 < tau2 && pose.is_none_or(|(r, t)| essential::in_front(r, t, &m.y1[i], &m.y2[i]))
}

/// MSAC score (sum of truncated squared Sampson errors, pixels^2) of the fundamental matrix
/// `f` starting from `base`; stops early once above `bail` (the score is then a lower bound).
#[inline]
fn msac_score(
    f: &Matrix3<f64>,
    pose: Cheirality<'_>,
    m: &Matches<'_>,
    tau2: f64,
    base: f64,
    bail: f64,
) -> (f64, usize) {
    let mut score = base;
    let mut inliers = 0;
    let n = m.px1.len();
    let mut start = 0;
    while start < n {
        let end = (start + 64).min(n);
        for i in start..end {
            let r2 = sampson_px(f, &m.px1[i], &m.px2[i]);
            if is_inlier(r2, tau2, pose, m, i) {
                score += r2;
                inliers += 1;
            } else {
                score += tau2;
            }
        }
        if score > bail {
            return (score, inliers);
        }
        start = end;
    }
    (score, inliers)
}

fn inlier_indices(
    f: &Matrix3<f64>,
    pose: Cheirality<'_>,
    m: &Matches<'_>,
    tau2: f64,
) -> Vec<usize> {
    (0..m.px1.len())
        .filter(|&i| is_inlier(sampson_px(f, &m.px1[i], &m.px2[i]), tau2, pose, m, i))
        .collect()
}

fn adaptive_iterations(inliers: usize, n: usize, m: usize, opts: &RansacOptions) -> usize {
    let w = inliers as f64 / n as f64;
    if w >= 0.9999 {
        return opts.min_iterations;
    }
    if w <= 1e-4 {
        return opts.max_iterations;
    }
    let miss = 1.0 - w.powi(m as i32);
    let k = (1.0 - opts.success_probability).ln() / miss.ln() * opts.iterations_multiplier;
    if k.is_finite() { (k.ceil() as usize).min(opts.max_iterations) } else { opts.max_iterations }
}

fn check_scores(scores: Option<&[f64]>, n: usize) -> Result<(), SolveError> {
    if let Some(s) = scores {
        if s.len() != n {
            return Err(SolveError::LengthMismatch { what: "scores and points", a: s.len(), b: n });
        }
        if let Some(i) = s.iter().position(|v| !v.is_finite()) {
            return Err(SolveError::NonFinite { what: "score", index: i, values: vec![s[i]] });
        }
    }
    Ok(())
}

/// Re-picks, among `(R, t)`, `(R, -t)` and the twisted pair, the factorisation of the same
/// essential matrix with the most of the correspondences `idx` (at most 500 of them) in
/// front of both cameras: the Sampson cost cannot tell them apart, so a refinement may wander
/// from one to another. Ties keep `(R, t)`.
fn fix_cheirality(
    r: Matrix3<f64>,
    t: Vector3<f64>,
    y1: &[Vector3<f64>],
    y2: &[Vector3<f64>],
    idx: &[usize],
) -> (Matrix3<f64>, Vector3<f64>) {
    let twisted = (t * t.transpose() * 2.0 - Matrix3::identity()) * r;
    let step = idx.len().div_ceil(500).max(1);
    let count = |r: &Matrix3<f64>, t: &Vector3<f64>| {
        idx.iter().step_by(step).filter(|&&i| essential::in_front(r, t, &y1[i], &y2[i])).count()
    };
    let mut best = ((r, t), count(&r, &t));
    for cand in [(r, -t), (twisted, t), (twisted, -t)] {
        let c = count(&cand.0, &cand.1);
        if c > best.1 {
            best = (cand, c);
        }
    }
    best.0
}

/// The rotation `R` minimising `sum |b2 - R b1|^2` over the bearing vectors of the matches
/// `idx` (orthogonal Procrustes / Kabsch through the SVD of `sum b2 b1^T`).
fn fit_rotation(y1: &[Vector3<f64>], y2: &[Vector3<f64>], idx: &[usize]) -> Option<Matrix3<f64>> {
    let mut h = Matrix3::zeros();
    for &i in idx {
        h += y2[i].normalize() * y1[i].normalize().transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let d = (u * v_t).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    r.iter().all(|v| v.is_finite()).then_some(r)
}

/// Centred, scaled points divided by the focal length (normalised image points).
fn at_focal(c: &[Vector3<f64>], f: f64) -> Vec<Vector3<f64>> {
    c.iter().map(|p| Vector3::new(p.x / f, p.y / f, 1.0)).collect()
}

/// A calibrated hypothesis: pose and its essential matrix.
#[derive(Clone, Copy)]
struct Hypothesis {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    score: f64,
}

/// The robust relative pose of pixel correspondences `x1[i] <-> x2[i]` between two
/// calibrated views (intrinsics `k1`, `k2`).
///
/// `scores` (higher is better, e.g. a matcher's confidence) switch the sampler to PROSAC;
/// `prior` filters matches, penalises hypotheses and takes over when too few inliers remain
/// (see [`PosePrior`]). Errors, as one sentence each, on fewer than five correspondences
/// (without a prior), non-finite values, identical points, or an invalid K.
///
/// A correspondence given more than once counts once (inliers, statistics; its inlier flag is
/// its first copy's): see `geometry::distinct`.
pub fn estimate_relative_pose(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    k1: &Matrix3<f64>,
    k2: &Matrix3<f64>,
    scores: Option<&[f64]>,
    prior: Option<&PosePrior>,
    opts: &RansacOptions,
) -> Result<PoseEstimate, SolveError> {
    let solve =
        |x1: &_, x2: &_, s: Option<&_>| relative_pose_of_distinct(x1, x2, k1, k2, s, prior, opts);
    on_distinct(x1, x2, scores, solve, |e| &mut e.inliers)
}

/// [`estimate_relative_pose`] of correspondences without repeats.
fn relative_pose_of_distinct(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    k1: &Matrix3<f64>,
    k2: &Matrix3<f64>,
    scores: Option<&[f64]>,
    prior: Option<&PosePrior>,
    opts: &RansacOptions,
) -> Result<PoseEstimate, SolveError> {
    let start = Instant::now();
    opts.check()?;
    if let Some(p) = prior {
        p.check()?;
    }
    check_points(x1, x2, if prior.is_some() { 0 } else { 5 })?;
    check_scores(scores, x1.len())?;
    let k1i = super::check_intrinsics("K1", k1)?;
    let k2i = super::check_intrinsics("K2", k2)?;
    let norm = |ki: &Matrix3<f64>, p: &Vector2<f64>| {
        let y = ki * Vector3::new(p.x, p.y, 1.0);
        y / y.z
    };
    let corr = Correspondences {
        y1: x1.iter().map(|p| norm(&k1i, p)).collect(),
        y2: x2.iter().map(|p| norm(&k2i, p)).collect(),
        s1: PixelScale::from_intrinsics(k1),
        s2: PixelScale::from_intrinsics(k2),
    };
    let n_all = corr.len();
    let tau = opts.max_epipolar_error;
    let tau2 = tau * tau;
    let mut stats = RansacStats::new(n_all);

    // (a) The prior's filter.
    let active: Vec<usize> = match prior {
        Some(p) => p.filter(&corr.y1, &corr.y2, tau / corr.mean_focal()),
        None => (0..n_all).collect(),
    };
    stats.num_after_prior_filter = active.len();
    let y1: Vec<Vector3<f64>> = active.iter().map(|&i| corr.y1[i]).collect();
    let y2: Vec<Vector3<f64>> = active.iter().map(|&i| corr.y2[i]).collect();
    let sub_scores: Option<Vec<f64>> = scores
        .filter(|_| opts.progressive_sampling)
        .map(|s| active.iter().map(|&i| s[i]).collect());
    let (s1, s2) = (corr.s1, corr.s2);
    let n = y1.len();
    let homogeneous = |p: &Vector2<f64>| Vector3::new(p.x, p.y, 1.0);
    let px1_all: Vec<Vector3<f64>> = x1.iter().map(homogeneous).collect();
    let px2_all: Vec<Vector3<f64>> = x2.iter().map(homogeneous).collect();
    let px1: Vec<Vector3<f64>> = active.iter().map(|&i| px1_all[i]).collect();
    let px2: Vec<Vector3<f64>> = active.iter().map(|&i| px2_all[i]).collect();
    let all = Matches { px1: &px1_all, px2: &px2_all, y1: &corr.y1, y2: &corr.y2 };
    let act = Matches { px1: &px1, px2: &px2, y1: &y1, y2: &y2 };
    // The fundamental matrix of a pose: Sampson errors in pixels.
    let k2it = k2i.transpose();
    let fund = |r: &Matrix3<f64>, t: &Vector3<f64>| k2it * essential_from_pose(r, t) * k1i;
    let prior_term = prior.and_then(|p| p.term(tau));
    let penalty = |r: &Matrix3<f64>, t: &Vector3<f64>| prior.map_or(0.0, |p| p.penalty(r, t, tau));

    let finish = |r: Matrix3<f64>,
                  t: Vector3<f64>,
                  mut stats: RansacStats,
                  source: PoseSource|
     -> Result<PoseEstimate, SolveError> {
        let f = fund(&r, &t);
        // The guard looks at every match the epipolar geometry explains, whatever its
        // cheirality: under a pure rotation the translation, hence the cheirality, is
        // arbitrary and would drop about half of the true matches.
        let epipolar = inlier_indices(&f, None, &all, tau2);
        let mut inl = inlier_indices(&f, Some((&r, &t)), &all, tau2);
        stats.model_score =
            msac_score(&f, Some((&r, &t)), &all, tau2, penalty(&r, &t), f64::INFINITY).0;
        let mut degeneracy = Degeneracy::NotChecked;
        let mut rotation = r;
        if opts.check_degeneracy && epipolar.len() >= 8 {
            let check = homography::check_homography(
                &corr.y1, &corr.y2, &s2, &epipolar, &r, tau, 200, opts.seed,
            );
            // The rotation that best explains the matches alone (not the pose's, which the
            // translation may have bent): does it leave them within the threshold?
            let r_rot = fit_rotation(&corr.y1, &corr.y2, &epipolar).unwrap_or(r);
            let near = (ROTATION_ONLY_TOLERANCE * tau).powi(2);
            let rot_only = epipolar
                .iter()
                .filter(|&&i| transfer_error_sq(&r_rot, &corr.y1[i], &corr.y2[i], &s2) < near)
                .count() as f64
                / epipolar.len() as f64;
            if rot_only >= 0.9 {
                rotation = r_rot;
            }
            stats.homography_inlier_ratio = check.homography_inlier_ratio;
            stats.median_parallax_deg = check.median_parallax_deg;
            stats.rotation_only_ratio = rot_only;
            degeneracy = if rot_only >= 0.9 {
                Degeneracy::PureRotation
            } else if check.homography_inlier_ratio >= 0.9 {
                Degeneracy::Planar
            } else {
                Degeneracy::None
            };
        }
        if degeneracy == Degeneracy::PureRotation {
            inl = epipolar; // the matches agree with the rotation; no depth to check
        }
        let r = rotation;
        let mut mask = vec![false; n_all];
        for &i in &inl {
            mask[i] = true;
        }
        stats.num_inliers = inl.len();
        stats.inlier_ratio = inl.len() as f64 / n_all as f64;
        if let Some((rs, ts)) =
            refine::pose_sigmas_deg(&r, &t, &corr.y1, &corr.y2, &corr.s1, &corr.s2, &inl)
        {
            stats.rotation_sigma_deg = rs;
            stats.translation_sigma_deg = ts;
        }
        let pose = to_relative_pose(&r, &t)
            .ok_or(SolveError::NoModel { inliers: inl.len(), total: n_all })?;
        stats.time_s = start.elapsed().as_secs_f64();
        Ok(PoseEstimate { pose, inliers: mask, stats, degeneracy, source })
    };

    // (c) Too few matches for RANSAC: the prior, refined where possible.
    let from_prior = |p: &PosePrior, stats: RansacStats| -> Result<PoseEstimate, SolveError> {
        let (r0, t0) = (p.r(), p.t());
        if active.is_empty() {
            return finish(r0, t0, stats, PoseSource::Prior);
        }
        let term = p.term(tau).or_else(|| PosePrior { weight: 1.0, ..*p }.term(tau));
        let idx: Vec<usize> = (0..n).collect();
        let (r, t, rs) =
            refine::refine_relative_pose(&r0, &t0, &y1, &y2, s1, s2, &idx, term, &opts.refine);
        let mut stats = stats;
        stats.refine = rs;
        stats.refinements += 1;
        finish(r, t, stats, PoseSource::PriorRefined)
    };

    if n < 5 {
        return match prior {
            Some(p) => from_prior(p, stats),
            None => Err(SolveError::TooFewCorrespondences { got: n, need: 5 }),
        };
    }

    let mut sampler = Sampler::new(opts.seed, n, 5, sub_scores.as_deref());
    let lo_opts = RefineOptions {
        loss: RobustLoss::Truncated { scale: tau },
        max_iterations: opts.lo_iterations,
        ..RefineOptions::default()
    };
    let solver = Calibrated {
        y1: &y1,
        y2: &y2,
        act,
        k1i,
        k2it,
        prior,
        prior_term,
        tau,
        tau2,
        s1,
        s2,
        lo_opts,
    };
    let Some((h, best_inliers)) = lo::lo_ransac(&solver, &mut sampler, n, opts, &mut stats) else {
        return match prior {
            Some(p) => from_prior(p, stats),
            None => Err(SolveError::NoModel { inliers: 0, total: n_all }),
        };
    };
    if best_inliers < opts.min_inliers.max(5)
        && let Some(p) = prior
    {
        return from_prior(p, stats);
    }
    let (mut r, mut t) = (h.r, h.t);
    if opts.final_refinement {
        let mut previous: Vec<usize> = Vec::new();
        for _ in 0..2 {
            let inl = inlier_indices(&fund(&r, &t), Some((&r, &t)), &act, tau2);
            if inl.len() < 5 || inl == previous {
                break;
            }
            let (r2, t2, rs) = refine::refine_relative_pose(
                &r,
                &t,
                &y1,
                &y2,
                s1,
                s2,
                &inl,
                prior_term,
                &opts.refine,
            );
            stats.refinements += 1;
            stats.refine = rs;
            (r, t) = fix_cheirality(r2, t2, &y1, &y2, &inl);
            previous = inl;
        }
    }
    finish(r, t, stats, PoseSource::Ransac)
}

/// The robust relative pose and shared focal length of two views from one camera whose
/// intrinsics are unknown but for the principal points `pp1`, `pp2` (pixels; the image
/// centres are a good guess) and square pixels: seven-point samples, the focal length
/// from each fundamental matrix, MSAC on the Sampson error in pixels, local optimisation
/// and a final refinement of (R, t, f).
///
/// The focal length is not determined when the optical axes meet (a fixating pair); the
/// estimate is then poor.
///
/// A correspondence given more than once counts once, as for [`estimate_relative_pose`].
pub fn estimate_shared_focal_relative_pose(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    pp1: &Vector2<f64>,
    pp2: &Vector2<f64>,
    scores: Option<&[f64]>,
    opts: &RansacOptions,
) -> Result<FocalPoseEstimate, SolveError> {
    let solve = |x1: &_, x2: &_, s: Option<&_>| shared_focal_of_distinct(x1, x2, pp1, pp2, s, opts);
    on_distinct(x1, x2, scores, solve, |e| &mut e.inliers)
}

/// Runs `solve` on the distinct correspondences (`geometry::distinct`) and spreads the
/// result's inlier flags (one per distinct correspondence, where `inliers` finds them) back to
/// every copy.
fn on_distinct<T>(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    scores: Option<&[f64]>,
    solve: impl FnOnce(&[Vector2<f64>], &[Vector2<f64>], Option<&[f64]>) -> Result<T, SolveError>,
    inliers: fn(&mut T) -> &mut Vec<bool>,
) -> Result<T, SolveError> {
    check_points(x1, x2, 0)?;
    check_scores(scores, x1.len())?;
    let Some(d) = super::distinct::distinct(x1, x2) else {
        return solve(x1, x2, scores);
    };
    let scores = scores.map(|s| d.pick(s));
    let mut value = solve(&d.pick(x1), &d.pick(x2), scores.as_deref())?;
    let flags = inliers(&mut value);
    *flags = d.spread(flags);
    Ok(value)
}

/// [`estimate_shared_focal_relative_pose`] of correspondences without repeats.
fn shared_focal_of_distinct(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    pp1: &Vector2<f64>,
    pp2: &Vector2<f64>,
    scores: Option<&[f64]>,
    opts: &RansacOptions,
) -> Result<FocalPoseEstimate, SolveError> {
    let start = Instant::now();
    opts.check()?;
    check_points(x1, x2, 7)?;
    check_scores(scores, x1.len())?;
    for (what, p) in [("principal point 1", pp1), ("principal point 2", pp2)] {
        if !p.x.is_finite() || !p.y.is_finite() {
            return Err(SolveError::NonFinite { what, index: 0, values: vec![p.x, p.y] });
        }
    }
    let n = x1.len();
    let mut scale = 0.0;
    for (p, c) in x1.iter().map(|p| (p, pp1)).chain(x2.iter().map(|p| (p, pp2))) {
        scale += (p - c).norm();
    }
    scale /= (2 * n) as f64;
    if !(scale > 1e-9) {
        scale = 1.0;
    }
    let c1: Vec<Vector3<f64>> = x1
        .iter()
        .map(|p| Vector3::new((p.x - pp1.x) / scale, (p.y - pp1.y) / scale, 1.0))
        .collect();
    let c2: Vec<Vector3<f64>> = x2
        .iter()
        .map(|p| Vector3::new((p.x - pp2.x) / scale, (p.y - pp2.y) / scale, 1.0))
        .collect();
    let tau = opts.max_epipolar_error / scale;
    let tau2 = tau * tau;
    let cm = Matches { px1: &c1, px2: &c2, y1: &c1, y2: &c2 };
    let mut stats = RansacStats::new(n);
    let fmat = focal_fundamental;
    let mut sampler = Sampler::new(opts.seed, n, 7, scores.filter(|_| opts.progressive_sampling));
    let lo_opts = RefineOptions {
        loss: RobustLoss::Truncated { scale: tau },
        max_iterations: opts.lo_iterations,
        ..RefineOptions::default()
    };
    let solver = SharedFocal { c1: &c1, c2: &c2, cm, tau2, lo_opts };
    let Some(((h, mut f), _)) = lo::lo_ransac(&solver, &mut sampler, n, opts, &mut stats) else {
        return Err(SolveError::NoModel { inliers: 0, total: n });
    };
    let (mut r, mut t) = (h.r, h.t);
    if opts.final_refinement {
        let ropts = RefineOptions { loss: opts.refine.loss.scaled(1.0 / scale), ..opts.refine };
        let inl = inlier_indices(&fmat(&r, &t, f), None, &cm, tau2);
        if inl.len() >= 7 {
            let (r2, t2, f2, rs) = refine::refine_shared_focal(&r, &t, f, &c1, &c2, &inl, &ropts);
            stats.refinements += 1;
            stats.refine = rs;
            (r, t) = fix_cheirality(r2, t2, &at_focal(&c1, f2), &at_focal(&c2, f2), &inl);
            f = f2;
        }
    }
    let fm = fmat(&r, &t, f);
    let inl = inlier_indices(&fm, None, &cm, tau2);
    let mut mask = vec![false; n];
    for &i in &inl {
        mask[i] = true;
    }
    stats.num_inliers = inl.len();
    stats.inlier_ratio = inl.len() as f64 / n as f64;
    // In pixels squared.
    stats.model_score = msac_score(&fm, None, &cm, tau2, 0.0, f64::INFINITY).0 * scale * scale;
    let pose =
        to_relative_pose(&r, &t).ok_or(SolveError::NoModel { inliers: inl.len(), total: n })?;
    stats.time_s = start.elapsed().as_secs_f64();
    Ok(FocalPoseEstimate { pose, focal: f * scale, inliers: mask, stats })
}

mod lo;
mod solvers;
use solvers::{Calibrated, SharedFocal, focal_fundamental};

#[cfg(test)]
mod tests;
