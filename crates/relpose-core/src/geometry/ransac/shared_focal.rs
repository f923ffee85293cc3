//! The shared-focal robust estimator behind [`estimate_shared_focal_relative_pose`]:
//! LO-RANSAC with seven-point samples, then a refinement of (R, t, f).
//!
//! [`estimate_shared_focal_relative_pose`]: super::estimate_shared_focal_relative_pose

use std::time::Instant;

use nalgebra::{Vector2, Vector3};

use super::solvers::{SharedFocal, focal_fundamental, focal_in_range};
use super::{
    Matches, RansacOptions, RansacStats, RobustFocalPose, Sampler, check_scores, fix_cheirality,
    inlier_indices, lo, msac_score,
};
use crate::geometry::refine::{self, RefineOptions, RobustLoss};
use crate::geometry::{SolveError, check_points, to_relative_pose};

/// Centred, scaled points divided by the focal length (normalised image points).
pub(super) fn at_focal(c: &[Vector3<f64>], f: f64) -> Vec<Vector3<f64>> {
    c.iter().map(|p| Vector3::new(p.x / f, p.y / f, 1.0)).collect()
}

/// [`estimate_shared_focal_relative_pose`] of correspondences without repeats.
///
/// [`estimate_shared_focal_relative_pose`]: super::estimate_shared_focal_relative_pose
pub(super) fn shared_focal_of_distinct(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    pp1: &Vector2<f64>,
    pp2: &Vector2<f64>,
    scores: Option<&[f64]>,
    opts: &RansacOptions,
) -> Result<RobustFocalPose, SolveError> {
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
            if focal_in_range(f2) {
                (r, t) = fix_cheirality(r2, t2, &at_focal(&c1, f2), &at_focal(&c2, f2), &inl);
                f = f2;
            }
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
    Ok(RobustFocalPose { pose, focal: f * scale, inliers: mask, stats })
}
