//! The calibrated robust estimator behind [`estimate_relative_pose`]: the prior's filter,
//! LO-RANSAC with five-point samples, the final refinement and the homography guard.
//!
//! [`estimate_relative_pose`]: super::estimate_relative_pose

use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};

use super::solvers::Calibrated;
use super::{
    Degeneracy, Matches, PoseSource, RansacOptions, RansacStats, RobustPose, Sampler, check_scores,
    fix_cheirality, inlier_indices, lo, msac_score,
};
use crate::geometry::essential::essential_from_pose;
use crate::geometry::homography::{self, transfer_error_sq};
use crate::geometry::prior::PosePrior;
use crate::geometry::refine::{self, RefineOptions, RobustLoss};
use crate::geometry::{Correspondences, PixelScale, SolveError, check_points, to_relative_pose};

/// How far, in inlier thresholds, a match may lie from where the best rotation alone puts it
/// and still count as explained by that rotation (the guard's [`Degeneracy::PureRotation`]):
/// the transfer error is two-dimensional and carries the keypoint noise of both images, where
/// the inlier threshold bounds a one-dimensional epipolar distance, so the rotation-only test
/// at one threshold missed pure rotations above about 0.3 px of noise.
pub const ROTATION_ONLY_TOLERANCE: f64 = 3.0;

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

/// [`estimate_relative_pose`] of correspondences without repeats.
///
/// [`estimate_relative_pose`]: super::estimate_relative_pose
pub(super) fn relative_pose_of_distinct(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    k1: &Matrix3<f64>,
    k2: &Matrix3<f64>,
    scores: Option<&[f64]>,
    prior: Option<&PosePrior>,
    opts: &RansacOptions,
) -> Result<RobustPose, SolveError> {
    let start = Instant::now();
    opts.check()?;
    if let Some(p) = prior {
        p.check()?;
    }
    check_points(x1, x2, if prior.is_some() { 0 } else { 5 })?;
    check_scores(scores, x1.len())?;
    let k1i = crate::geometry::check_intrinsics("K1", k1)?;
    let k2i = crate::geometry::check_intrinsics("K2", k2)?;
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
     -> Result<RobustPose, SolveError> {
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
        Ok(RobustPose { pose, inliers: mask, stats, degeneracy, source })
    };

    // (c) Too few matches for RANSAC: the prior, refined where possible.
    let from_prior = |p: &PosePrior, stats: RansacStats| -> Result<RobustPose, SolveError> {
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
