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

/// Matches scored at a time: the Sampson errors of a block are computed without branches (the
/// compiler interleaves the independent matches), then the block is classified.
const BLOCK: usize = 64;

/// The squared Sampson errors, in pixels, of `b^T F a = 0` for the pixel points (`z = 1`) of
/// matches `start..start + num.len()`, as numerator `num` and denominator `den` (the same
/// value as [`super::sampson_sq`] on normalised points, in fewer operations): the caller
/// compares `num < tau2 den` and divides only for the matches under the threshold. A
/// denominator of zero (a point on both epipoles) stands for an error of zero.
///
/// [`super::sampson_sq`]: crate::geometry::sampson_sq
#[inline]
fn sampson_block(
    f: &Matrix3<f64>,
    m: &Matches<'_>,
    start: usize,
    num: &mut [f64],
    den: &mut [f64],
) {
    let end = start + num.len();
    let pairs = m.px1[start..end].iter().zip(&m.px2[start..end]);
    for ((a, b), (nk, dk)) in pairs.zip(num.iter_mut().zip(den.iter_mut())) {
        let g0 = f.m11 * a.x + f.m12 * a.y + f.m13;
        let g1 = f.m21 * a.x + f.m22 * a.y + f.m23;
        let g2 = f.m31 * a.x + f.m32 * a.y + f.m33;
        let h0 = f.m11 * b.x + f.m21 * b.y + f.m31;
        let h1 = f.m12 * b.x + f.m22 * b.y + f.m32;
        let c = b.x * g0 + b.y * g1 + g2;
        *nk = c * c;
        *dk = g0 * g0 + g1 * g1 + h0 * h0 + h1 * h1;
    }
}

/// The squared Sampson error of a match of [`sampson_block`] when it is under `tau2`.
#[inline]
fn under_threshold(num: f64, den: f64, tau2: f64) -> Option<f64> {
    if den > 0.0 { (num < tau2 * den).then(|| num / den) } else { (0.0 < tau2).then_some(0.0) }
}

/// Whether match `i`, under the threshold, triangulates in front of both cameras of `pose`.
#[inline]
fn in_front(pose: Cheirality<'_>, m: &Matches<'_>, i: usize) -> bool {
    pose.is_none_or(|(r, t)| essential::in_front(r, t, &m.y1[i], &m.y2[i]))
}

/// Visits the inliers of `f` (and `pose`) block by block: `visit(state, i, r2)` for each
/// inlier `i` with squared error `r2`, then `after(state, end)` once the matches before `end`
/// are done; stops when `after` returns false.
#[inline]
fn for_each_inlier<S>(
    f: &Matrix3<f64>,
    pose: Cheirality<'_>,
    m: &Matches<'_>,
    tau2: f64,
    state: &mut S,
    visit: impl Fn(&mut S, usize, f64),
    after: impl Fn(&mut S, usize) -> bool,
) {
    let n = m.px1.len();
    let (mut num, mut den) = ([0.0; BLOCK], [0.0; BLOCK]);
    let mut start = 0;
    while start < n {
        let len = BLOCK.min(n - start);
        sampson_block(f, m, start, &mut num[..len], &mut den[..len]);
        for (k, (&nk, &dk)) in num[..len].iter().zip(&den[..len]).enumerate() {
            if let Some(r2) = under_threshold(nk, dk, tau2)
                && in_front(pose, m, start + k)
            {
                visit(state, start + k, r2);
            }
        }
        start += len;
        if !after(state, start) {
            return;
        }
    }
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
    // Outliers are counted, not summed: each adds tau2.
    let mut s = (0.0, 0usize, base); // inlier sum, inliers, score
    for_each_inlier(
        f,
        pose,
        m,
        tau2,
        &mut s,
        |s, _, r2| {
            s.0 += r2;
            s.1 += 1;
        },
        |s, done| {
            s.2 = base + s.0 + (done - s.1) as f64 * tau2;
            s.2 <= bail
        },
    );
    (s.2, s.1)
}

pub(super) fn inlier_indices(
    f: &Matrix3<f64>,
    pose: Cheirality<'_>,
    m: &Matches<'_>,
    tau2: f64,
) -> Vec<usize> {
    let mut out = Vec::new();
    for_each_inlier(f, pose, m, tau2, &mut out, |out, i, _| out.push(i), |_, _| true);
    out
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
