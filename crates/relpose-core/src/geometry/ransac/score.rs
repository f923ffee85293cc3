//! MSAC scoring: the Sampson error in pixels, which matches are inliers (cheirality
//! included), and the adaptive number of iterations.

use nalgebra::{Matrix3, Vector3};

use super::RansacOptions;
use crate::geometry::essential;

/// The pose whose cheirality an inlier must satisfy: a match within the threshold that
/// triangulates behind either camera is scored as an outlier (as PoseLib does). Without it
/// (fundamental matrices) only the epipolar error counts.
pub(super) type Cheirality<'a> = Option<(&'a Matrix3<f64>, &'a Vector3<f64>)>;

/// Matches as the scorer reads them: pixel coordinates (`z = 1`) for the Sampson error
/// under a fundamental matrix, and normalised image points for the cheirality of a pose.
#[derive(Clone, Copy)]
pub(super) struct Matches<'a> {
    pub(super) px1: &'a [Vector3<f64>],
    pub(super) px2: &'a [Vector3<f64>],
    pub(super) y1: &'a [Vector3<f64>],
    pub(super) y2: &'a [Vector3<f64>],
}

/// The squared Sampson error, in pixels, of `b^T F a = 0` for pixel points with `z = 1`
/// (the same value as [`super::sampson_sq`] on normalised points, in fewer operations).
///
/// [`super::sampson_sq`]: crate::geometry::sampson_sq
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
pub(super) fn msac_score(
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

pub(super) fn inlier_indices(
    f: &Matrix3<f64>,
    pose: Cheirality<'_>,
    m: &Matches<'_>,
    tau2: f64,
) -> Vec<usize> {
    (0..m.px1.len())
        .filter(|&i| is_inlier(sampson_px(f, &m.px1[i], &m.px2[i]), tau2, pose, m, i))
        .collect()
}

pub(super) fn adaptive_iterations(
    inliers: usize,
    n: usize,
    m: usize,
    opts: &RansacOptions,
) -> usize {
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
