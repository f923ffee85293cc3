//! The two problems of the LO-RANSAC loop ([`super::lo`]): a calibrated pose from five-point
//! samples, and a pose with a shared focal length from seven-point samples.

use nalgebra::{Matrix3, Vector3};

use super::lo::Solver;
use super::{Hypothesis, Matches, at_focal, fix_cheirality, inlier_indices, msac_score};
use crate::geometry::PixelScale;
use crate::geometry::essential::{self, essential_from_pose};
use crate::geometry::focal;
use crate::geometry::prior::PosePrior;
use crate::geometry::refine::{self, PriorTerm, RefineOptions};

/// Calibrated views: normalised points, Sampson errors in pixels through K, an optional prior.
pub(super) struct Calibrated<'a> {
    pub y1: &'a [Vector3<f64>],
    pub y2: &'a [Vector3<f64>],
    pub act: Matches<'a>,
    pub k1i: Matrix3<f64>,
    pub k2it: Matrix3<f64>,
    pub prior: Option<&'a PosePrior>,
    pub prior_term: Option<PriorTerm>,
    pub tau: f64,
    pub tau2: f64,
    pub s1: PixelScale,
    pub s2: PixelScale,
    pub lo_opts: RefineOptions,
}

impl Calibrated<'_> {
    /// The fundamental matrix of a pose.
    pub fn fund(&self, r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix3<f64> {
        self.k2it * essential_from_pose(r, t) * self.k1i
    }

    /// The prior's penalty of a pose (0 without a prior).
    pub fn penalty(&self, r: &Matrix3<f64>, t: &Vector3<f64>) -> f64 {
        self.prior.map_or(0.0, |p| p.penalty(r, t, self.tau))
    }

    fn msac(&self, r: &Matrix3<f64>, t: &Vector3<f64>, bail: f64) -> (f64, usize) {
        msac_score(&self.fund(r, t), Some((r, t)), &self.act, self.tau2, self.penalty(r, t), bail)
    }
}

impl Solver<5> for Calibrated<'_> {
    type Model = Hypothesis;
    // As PoseLib: a minimal model is locally optimised whenever it beats the best *minimal*
    // model so far (not the optimised best), so new basins keep being explored.
    const FROM_MINIMAL: bool = true;

    fn score(model: &Hypothesis) -> f64 {
        model.score
    }

    fn minimal(&self, sample: &[usize; 5], bail: f64) -> Option<(Hypothesis, usize)> {
        let a: [Vector3<f64>; 5] = std::array::from_fn(|k| self.y1[sample[k]]);
        let b: [Vector3<f64>; 5] = std::array::from_fn(|k| self.y2[sample[k]]);
        let mut improved: Option<(Hypothesis, usize)> = None;
        for e in essential::five_point_with(&a, &b, false) {
            for (r, t) in essential::poses_in_front(&e, &a, &b) {
                let bail = improved.map_or(bail, |(h, _)| h.score.min(bail));
                let (score, inl) = self.msac(&r, &t, bail);
                if score < bail {
                    improved = Some((Hypothesis { r, t, score }, inl));
                }
            }
        }
        improved
    }

    fn optimise(
        &self,
        mut h: Hypothesis,
        mut h_inliers: usize,
        stats: &mut super::RansacStats,
    ) -> (Hypothesis, usize) {
        let (y1, y2, act, tau2) = (self.y1, self.y2, &self.act, self.tau2);
        for round in 0..3 {
            let f = self.fund(&h.r, &h.t);
            // As PoseLib: the truncated-loss refinement runs over the matches within
            // sqrt(5) thresholds, so that near-inliers can join.
            let near = inlier_indices(&f, Some((&h.r, &h.t)), act, 5.0 * tau2);
            if near.len() < 6 {
                break;
            }
            stats.refinements += 1;
            let mut cands = Vec::with_capacity(2);
            let (r, t, _) = refine::refine_relative_pose(
                &h.r,
                &h.t,
                y1,
                y2,
                self.s1,
                self.s2,
                &near,
                self.prior_term,
                &self.lo_opts,
            );
            let (r, t) = fix_cheirality(r, t, y1, y2, &near);
            cands.push((r, t));
            let inl = inlier_indices(&f, Some((&h.r, &h.t)), act, tau2);
            if round == 0 && inl.len() >= 16 {
                let (a8, b8): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) =
                    inl.iter().map(|&i| (y1[i], y2[i])).unzip();
                if let Some(((r8, t8), _)) = essential::eight_point(&a8, &b8, None)
                    .and_then(|e8| essential::best_factorisation(&e8, &a8, &b8))
                {
                    cands.push((r8, t8));
                }
            }
            let before = h.score;
            for (r, t) in cands {
                let (score, inl) = self.msac(&r, &t, h.score);
                if score < h.score {
                    h = Hypothesis { r, t, score };
                    h_inliers = inl;
                }
            }
            if h.score >= before * (1.0 - 1e-6) {
                break;
            }
        }
        (h, h_inliers)
    }
}

/// The fundamental matrix of a pose between views of one focal length `f` (centred, scaled
/// pixels).
pub(super) fn focal_fundamental(r: &Matrix3<f64>, t: &Vector3<f64>, f: f64) -> Matrix3<f64> {
    let ki = Matrix3::new(1.0 / f, 0.0, 0.0, 0.0, 1.0 / f, 0.0, 0.0, 0.0, 1.0);
    ki * essential_from_pose(r, t) * ki
}

/// Whether a shared focal length (centred, scaled pixels) is one the estimator keeps: a
/// refinement towards parallel optical axes can drive it to infinity.
pub(super) fn focal_in_range(f: f64) -> bool {
    (0.05..=50.0).contains(&f)
}

/// One camera of unknown focal length: centred, scaled pixels, epipolar errors only.
pub(super) struct SharedFocal<'a> {
    pub c1: &'a [Vector3<f64>],
    pub c2: &'a [Vector3<f64>],
    pub cm: Matches<'a>,
    pub tau2: f64,
    pub lo_opts: RefineOptions,
}

impl Solver<7> for SharedFocal<'_> {
    type Model = (Hypothesis, f64);
    const FROM_MINIMAL: bool = false;

    fn score(model: &(Hypothesis, f64)) -> f64 {
        model.0.score
    }

    fn minimal(&self, sample: &[usize; 7], bail: f64) -> Option<((Hypothesis, f64), usize)> {
        let a: [Vector3<f64>; 7] = std::array::from_fn(|k| self.c1[sample[k]]);
        let b: [Vector3<f64>; 7] = std::array::from_fn(|k| self.c2[sample[k]]);
        let mut improved: Option<((Hypothesis, f64), usize)> = None;
        for fm in focal::seven_point(&a, &b) {
            let Some(f) = focal::shared_focal_from_fundamental(&fm) else {
                continue;
            };
            if !focal_in_range(f) {
                continue;
            }
            let k = Matrix3::new(f, 0.0, 0.0, 0.0, f, 0.0, 0.0, 0.0, 1.0);
            let e = k * fm * k;
            let ya: Vec<Vector3<f64>> =
                a.iter().map(|p| Vector3::new(p.x / f, p.y / f, 1.0)).collect();
            let yb: Vec<Vector3<f64>> =
                b.iter().map(|p| Vector3::new(p.x / f, p.y / f, 1.0)).collect();
            let Some(((r, t), count)) = essential::best_factorisation(&e, &ya, &yb) else {
                continue;
            };
            if count < 7 {
                continue;
            }
            let bail = improved.map_or(bail, |((h, _), _)| h.score.min(bail));
            let (score, inl) =
                msac_score(&focal_fundamental(&r, &t, f), None, &self.cm, self.tau2, 0.0, bail);
            if score < bail {
                improved = Some(((Hypothesis { r, t, score }, f), inl));
            }
        }
        improved
    }

    fn optimise(
        &self,
        (mut h, mut f): (Hypothesis, f64),
        mut best_inliers: usize,
        stats: &mut super::RansacStats,
    ) -> ((Hypothesis, f64), usize) {
        let (c1, c2, cm, tau2) = (self.c1, self.c2, &self.cm, self.tau2);
        for _ in 0..3 {
            let inl = inlier_indices(&focal_fundamental(&h.r, &h.t, f), None, cm, tau2);
            if inl.len() < 8 {
                break;
            }
            stats.refinements += 1;
            let (r, t, f2, _) =
                refine::refine_shared_focal(&h.r, &h.t, f, c1, c2, &inl, &self.lo_opts);
            if !focal_in_range(f2) {
                break;
            }
            let (r, t) = fix_cheirality(r, t, &at_focal(c1, f2), &at_focal(c2, f2), &inl);
            let (score, inl) =
                msac_score(&focal_fundamental(&r, &t, f2), None, cm, tau2, 0.0, h.score);
            if score < h.score * (1.0 - 1e-6) {
                h = Hypothesis { r, t, score };
                f = f2;
                best_inliers = inl;
            } else {
                break;
            }
        }
        ((h, f), best_inliers)
    }
}
