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

mod hypothesis;
mod lo;
mod options;
mod relative_pose;
mod sampler;
mod score;
mod shared_focal;
mod solvers;
mod stats;

use nalgebra::{Matrix3, Vector2};

pub use options::RansacOptions;
pub use relative_pose::ROTATION_ONLY_TOLERANCE;
pub use stats::{Degeneracy, PoseSource, RansacStats};

use super::prior::PosePrior;
use super::{SolveError, check_points};
use crate::RelativePose;
use relative_pose::relative_pose_of_distinct;
use shared_focal::shared_focal_of_distinct;

// What the loop (lo.rs), the solvers (solvers.rs) and the estimators take from here.
use hypothesis::{Hypothesis, fix_cheirality};
use sampler::Sampler;
use score::{Matches, adaptive_iterations, inlier_indices, msac_score};
use shared_focal::at_focal;

/// The result of [`estimate_relative_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct RobustPose {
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
pub struct RobustFocalPose {
    /// The relative pose (camera 1 to camera 2, unit t).
    pub pose: RelativePose,
    /// The shared focal length, pixels.
    pub focal: f64,
    /// Whether each correspondence is an inlier.
    pub inliers: Vec<bool>,
    /// Statistics.
    pub stats: RansacStats,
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
) -> Result<RobustPose, SolveError> {
    let solve =
        |x1: &_, x2: &_, s: Option<&_>| relative_pose_of_distinct(x1, x2, k1, k2, s, prior, opts);
    on_distinct(x1, x2, scores, solve, |e| &mut e.inliers)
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
) -> Result<RobustFocalPose, SolveError> {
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

#[cfg(test)]
mod tests;
