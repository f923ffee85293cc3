//! Non-linear refinement of a relative pose: Levenberg-Marquardt on the essential manifold
//! (rotation `exp([w]_x) R`, translation on the unit sphere) minimising a robust loss of the
//! Sampson error in pixels, optionally with a pose prior and (for uncalibrated pairs) the
//! shared focal length.
//!
//! Every accepted step lowers the robust cost; a step that would raise it is rejected and
//! the damping raised, so the returned cost is never above the initial one.

mod focal;
mod lm;
mod loss;

pub use focal::refine_shared_focal;
pub(crate) use lm::{LmProblem, levenberg_marquardt, tangent_basis};
pub use loss::RobustLoss;

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use super::essential::skew;
use super::{PixelScale, sampson_parts};

/// Options of [`refine_relative_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOptions {
    /// The robust loss on the Sampson error in pixels.
    pub loss: RobustLoss,
    /// At most this many linearisations.
    pub max_iterations: usize,
    /// Stop when the largest gradient entry falls below this.
    pub gradient_tolerance: f64,
    /// Stop when a step moves the parameters by less than this (radians).
    pub step_tolerance: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            loss: RobustLoss::Cauchy { scale: 1.0 },
            max_iterations: 100,
            gradient_tolerance: 1e-10,
            step_tolerance: 1e-10,
        }
    }
}

/// What a refinement did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefineStats {
    /// Linearisations.
    pub iterations: usize,
    /// Accepted steps.
    pub accepted_steps: usize,
    /// Robust cost before.
    pub initial_cost: f64,
    /// Robust cost after (never above `initial_cost`).
    pub final_cost: f64,
    /// Whether a tolerance (not the iteration cap) ended it.
    pub converged: bool,
}

/// A soft pose prior inside the refinement: extra residuals
/// `sqrt(weight) * threshold * (rotation error, translation error) / sigma` (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorTerm {
    /// Prior rotation.
    pub r: Matrix3<f64>,
    /// Prior unit translation.
    pub t: Vector3<f64>,
    /// Pixels per radian of deviation: `sqrt(weight) * threshold / sigma`.
    pub scale: f64,
}

/// The relative pose problem: data in normalised coordinates with pixel scales.
struct PoseProblem<'a> {
    y1: &'a [Vector3<f64>],
    y2: &'a [Vector3<f64>],
    indices: &'a [usize],
    s1: PixelScale,
    s2: PixelScale,
    prior: Option<PriorTerm>,
}

struct PosePrepared {
    e: Matrix3<f64>,
    gens: [Matrix3<f64>; 5],
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

/// The essential matrix and its derivatives along the five manifold directions.
fn pose_generators(r: &Matrix3<f64>, t: &Vector3<f64>) -> (Matrix3<f64>, [Matrix3<f64>; 5]) {
    let tx = skew(t);
    let (b0, b1) = tangent_basis(t);
    let gens = [
        tx * skew(&Vector3::x()) * r,
        tx * skew(&Vector3::y()) * r,
        tx * skew(&Vector3::z()) * r,
        skew(&b0) * r,
        skew(&b1) * r,
    ];
    (tx * r, gens)
}

/// Signed Sampson residual and its gradient along the generators `gens` (d E / d p).
#[inline]
fn sampson_jacobian<const D: usize>(
    e: &Matrix3<f64>,
    gens: &[Matrix3<f64>],
    y1: &Vector3<f64>,
    y2: &Vector3<f64>,
    s1: &PixelScale,
    s2: &PixelScale,
) -> (f64, SVector<f64, D>) {
    let (c, g, h, d) = sampson_parts(e, y1, y2, s1, s2);
    let mut j = SVector::<f64, D>::zeros();
    if !(d > 1e-300) {
        return (0.0, j);
    }
    let inv_sqrt = 1.0 / d.sqrt();
    let r = c * inv_sqrt;
    let k = c * inv_sqrt / d;
    let u = s2.gram(&g);
    let v = s1.gram(&h);
    for (idx, gk) in gens.iter().enumerate() {
        let gy1 = gk * y1;
        let gv = gk * v;
        j[idx] = y2.dot(&gy1) * inv_sqrt - k * (u.dot(&gy1) + y2.dot(&gv));
    }
    (r, j)
}

#[inline]
fn signed_sampson(
    e: &Matrix3<f64>,
    y1: &Vector3<f64>,
    y2: &Vector3<f64>,
    s1: &PixelScale,
    s2: &PixelScale,
) -> f64 {
    let (c, _, _, d) = sampson_parts(e, y1, y2, s1, s2);
    if d > 1e-300 { c / d.sqrt() } else { 0.0 }
}

/// The prior's five residuals (rotation vector, translation tangent components) and their
/// approximate Jacobians (identity blocks).
fn prior_residual(p: &PriorTerm, r: &Matrix3<f64>, t: &Vector3<f64>, i: usize) -> f64 {
    if i < 3 {
        let w = Rotation3::from_matrix_unchecked(r * p.r.transpose()).scaled_axis();
        p.scale * w[i]
    } else {
        let (b0, b1) = tangent_basis(&p.t);
        let b = if i == 3 { b0 } else { b1 };
        p.scale * b.dot(t)
    }
}

impl LmProblem<5> for PoseProblem<'_> {
    type State = (Matrix3<f64>, Vector3<f64>);
    type Prepared = PosePrepared;

    fn prepare(&self, s: &Self::State) -> PosePrepared {
        let (e, gens) = pose_generators(&s.0, &s.1);
        PosePrepared { e, gens, r: s.0, t: s.1 }
    }
    fn n_robust(&self) -> usize {
        self.indices.len()
    }
    fn n_plain(&self) -> usize {
        if self.prior.is_some() { 5 } else { 0 }
    }
    fn residual(&self, p: &PosePrepared, i: usize) -> f64 {
        if let Some(k) = self.indices.get(i) {
            signed_sampson(&p.e, &self.y1[*k], &self.y2[*k], &self.s1, &self.s2)
        } else if let Some(pr) = &self.prior {
            prior_residual(pr, &p.r, &p.t, i - self.indices.len())
        } else {
            0.0
        }
    }
    fn linearize(&self, p: &PosePrepared, i: usize) -> (f64, SVector<f64, 5>) {
        if let Some(k) = self.indices.get(i) {
            return sampson_jacobian::<5>(
                &p.e,
                &p.gens,
                &self.y1[*k],
                &self.y2[*k],
                &self.s1,
                &self.s2,
            );
        }
        let Some(pr) = &self.prior else {
            return (0.0, SVector::zeros());
        };
        let m = i - self.indices.len();
        let r = prior_residual(pr, &p.r, &p.t, m);
        let mut j = SVector::<f64, 5>::zeros();
        if m < 3 {
            j[m] = pr.scale;
        } else {
            let (pb0, pb1) = tangent_basis(&pr.t);
            let pb = if m == 3 { pb0 } else { pb1 };
            let (b0, b1) = tangent_basis(&p.t);
            j[3] = pr.scale * pb.dot(&b0);
            j[4] = pr.scale * pb.dot(&b1);
        }
        (r, j)
    }
    fn retract(&self, s: &Self::State, dx: &SVector<f64, 5>) -> Self::State {
        let w = Vector3::new(dx[0], dx[1], dx[2]);
        let r = Rotation3::new(w).into_inner() * s.0;
        let (b0, b1) = tangent_basis(&s.1);
        let t = (s.1 + b0 * dx[3] + b1 * dx[4]).normalize();
        (r, t)
    }
}

/// How well the correspondences `indices` (normalised points `y1`, `y2`, pixel scales `s1`,
/// `s2`) determine the pose `(R, t)`: the standard deviations, degrees, of its rotation and of
/// its translation direction along their worst-determined axes, from the Gauss-Newton
/// covariance of the Sampson errors (the noise estimated from their residuals). A flat cost
/// (a tiny baseline, a translation the matches barely constrain) gives large values; `None`
/// with fewer than 6 correspondences or a singular system.
pub fn pose_sigmas_deg(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    y1: &[Vector3<f64>],
    y2: &[Vector3<f64>],
    s1: &PixelScale,
    s2: &PixelScale,
    indices: &[usize],
) -> Option<(f64, f64)> {
    if indices.len() < 6 || indices.iter().any(|&i| i >= y1.len() || i >= y2.len()) {
        return None;
    }
    let (e, gens) = pose_generators(r, t);
    let mut h = SMatrix::<f64, 5, 5>::zeros();
    let mut squares = 0.0;
    for &i in indices {
        let (res, j) = sampson_jacobian::<5>(&e, &gens, &y1[i], &y2[i], s1, s2);
        h += j * j.transpose();
        squares += res * res;
    }
    let noise = squares / (indices.len() - 5) as f64;
    let cov = h.try_inverse()? * noise.max(1e-12);
    let worst = |values: &[f64]| values.iter().copied().fold(0.0_f64, f64::max).sqrt().to_degrees();
    let rotation =
        worst(cov.fixed_view::<3, 3>(0, 0).clone_owned().symmetric_eigenvalues().as_slice());
    let translation =
        worst(cov.fixed_view::<2, 2>(3, 3).clone_owned().symmetric_eigenvalues().as_slice());
    (rotation.is_finite() && translation.is_finite())
        .then_some((rotation.min(180.0), translation.min(180.0)))
}

/// Refines `(R, t)` (unit t) on the correspondences `indices` of normalised points `y1`,
/// `y2` with pixel scales `s1`, `s2`, minimising the robust loss of the Sampson error in
/// pixels (plus the prior's penalty when given).
#[allow(clippy::too_many_arguments)]
pub fn refine_relative_pose(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    y1: &[Vector3<f64>],
    y2: &[Vector3<f64>],
    s1: PixelScale,
    s2: PixelScale,
    indices: &[usize],
    prior: Option<PriorTerm>,
    opts: &RefineOptions,
) -> (Matrix3<f64>, Vector3<f64>, RefineStats) {
    let t0 = t.try_normalize(1e-300).unwrap_or_else(Vector3::z);
    if !opts.loss.check() || indices.iter().any(|&i| i >= y1.len() || i >= y2.len()) {
        return (*r, t0, RefineStats::default());
    }
    let problem = PoseProblem { y1, y2, indices, s1, s2, prior };
    let ((r, t), stats) = levenberg_marquardt(&problem, (*r, t0), opts);
    (r, t, stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn losses_by_name_need_a_positive_finite_scale() {
        assert_eq!(RobustLoss::from_name("cauchy", 2.0), Ok(RobustLoss::Cauchy { scale: 2.0 }));
        assert_eq!(RobustLoss::from_name("none", f64::NAN), Ok(RobustLoss::Trivial));
        for bad in [f64::NAN, -1.0, 0.0, f64::INFINITY] {
            let e = RobustLoss::from_name("huber", bad).unwrap_err();
            assert!(e.contains("loss_scale must be"), "{e}");
        }
        assert!(RobustLoss::from_name("l1", 1.0).unwrap_err().contains("known: trivial"));
    }
    use crate::geometry::testdata::{random_rotation, random_scene};
    use crate::rng::Rng;
    use proptest::prelude::*;

    fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        (((a * b.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let scene = random_scene(3, 10, 2, 0.5, 0.0);
        let idx: Vec<usize> = (0..10).collect();
        let p = PoseProblem {
            y1: &scene.y1,
            y2: &scene.y2,
            indices: &idx,
            s1: PixelScale::from_intrinsics(&scene.k1),
            s2: PixelScale::from_intrinsics(&scene.k2),
            prior: None,
        };
        let state = (scene.r, scene.t.normalize());
        let prep = p.prepare(&state);
        for i in 0..10 {
            let (r, j) = p.linearize(&prep, i);
            for k in 0..5 {
                let mut dx = SVector::<f64, 5>::zeros();
                dx[k] = 1e-6;
                let plus = p.residual(&p.prepare(&p.retract(&state, &dx)), i);
                dx[k] = -1e-6;
                let minus = p.residual(&p.prepare(&p.retract(&state, &dx)), i);
                let num = (plus - minus) / 2e-6;
                assert!(
                    (num - j[k]).abs() < 1e-5 * (1.0 + num.abs()),
                    "{i} {k}: {num} vs {}",
                    j[k]
                );
            }
            assert!((r - p.residual(&prep, i)).abs() < 1e-12);
        }
    }

    #[test]
    fn refinement_recovers_the_pose_from_a_perturbed_start() {
        let scene = random_scene(11, 200, 2, 0.5, 0.0);
        let idx: Vec<usize> = (0..200).collect();
        let mut rng = Rng::new(1, 2);
        let r0 = random_rotation(&mut rng, 0.05).into_inner() * scene.r;
        let t0 = (scene.t.normalize() + rng.unit_vector() * 0.1).normalize();
        let (r, t, stats) = refine_relative_pose(
            &r0,
            &t0,
            &scene.y1,
            &scene.y2,
            PixelScale::from_intrinsics(&scene.k1),
            PixelScale::from_intrinsics(&scene.k2),
            &idx,
            None,
            &RefineOptions::default(),
        );
        assert!(stats.final_cost < stats.initial_cost);
        assert!(angle(&r, &scene.r).to_degrees() < 0.2, "{}", angle(&r, &scene.r).to_degrees());
        assert!(t.dot(&scene.t.normalize()).acos().to_degrees() < 1.0);
    }

    #[test]
    fn focal_refinement_recovers_focal_length() {
        let scene = random_scene(5, 300, 3, 0.0, 0.0);
        let f_true = scene.k1[(0, 0)];
        // One square-pixel camera for both views.
        let mut k = scene.k1;
        k[(1, 1)] = k[(0, 0)];
        let centred = |y: &Vector3<f64>| {
            let p = k * y;
            Vector3::new((p.x / p.z - k[(0, 2)]) / 1000.0, (p.y / p.z - k[(1, 2)]) / 1000.0, 1.0)
        };
        let x1: Vec<Vector3<f64>> = scene.y1.iter().map(centred).collect();
        let x2: Vec<Vector3<f64>> = scene.y2.iter().map(centred).collect();
        let idx: Vec<usize> = (0..300).collect();
        let mut rng = Rng::new(4, 4);
        let r0 = random_rotation(&mut rng, 0.03).into_inner() * scene.r;
        let (r, _t, f, stats) = refine_shared_focal(
            &r0,
            &scene.t,
            f_true / 1000.0 * 1.1,
            &x1,
            &x2,
            &idx,
            &RefineOptions { loss: RobustLoss::Trivial, ..Default::default() },
        );
        assert!(stats.final_cost < 1e-12, "{stats:?}");
        assert!((f * 1000.0 / f_true - 1.0).abs() < 1e-6, "{} vs {f_true}", f * 1000.0);
        assert!(angle(&r, &scene.r) < 1e-5, "{}", angle(&r, &scene.r));
    }

    proptest! {
        #[test]
        fn refinement_never_increases_the_robust_cost(
            seed in 0u64..5000,
            loss_kind in 0u8..4,
            outliers in 0.0f64..0.6,
            perturb in 0.0f64..0.3,
        ) {
            let scene = random_scene(seed, 60, (seed % 3) as u8, 1.0, outliers);
            let idx: Vec<usize> = (0..60).collect();
            let mut rng = Rng::new(seed, 9);
            let r0 = random_rotation(&mut rng, perturb).into_inner() * scene.r;
            let t0 = (scene.t.normalize() + rng.unit_vector() * perturb).normalize();
            let loss = match loss_kind {
                0 => RobustLoss::Trivial,
                1 => RobustLoss::Huber { scale: 1.0 },
                2 => RobustLoss::Cauchy { scale: 1.0 },
                _ => RobustLoss::Truncated { scale: 2.0 },
            };
            let prior = (seed % 2 == 0).then(|| PriorTerm { r: scene.r, t: scene.t.normalize(), scale: 5.0 });
            let (_, _, stats) = refine_relative_pose(
                &r0, &t0, &scene.y1, &scene.y2,
                PixelScale::from_intrinsics(&scene.k1), PixelScale::from_intrinsics(&scene.k2),
                &idx, prior, &RefineOptions { loss, max_iterations: 20, ..Default::default() },
            );
            prop_assert!(stats.final_cost <= stats.initial_cost, "{:?}", stats);
        }
    }
}
