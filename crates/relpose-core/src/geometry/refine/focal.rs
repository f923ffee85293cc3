//! Refinement of a pair sharing one unknown focal length: the pose and log f
//! ([`refine_shared_focal`]).

use nalgebra::{Matrix3, Rotation3, SVector, Vector3};

use super::{
    LmProblem, RefineOptions, RefineStats, levenberg_marquardt, pose_generators, sampson_jacobian,
    signed_sampson, tangent_basis,
};
use crate::geometry::PixelScale;

/// The shared-focal problem: centred, scaled pixel coordinates `x` (z = 1), `K = diag(f, f,
/// 1)` in those units; parameters: rotation (3), translation (2), log f (1).
struct FocalProblem<'a> {
    x1: &'a [Vector3<f64>],
    x2: &'a [Vector3<f64>],
    indices: &'a [usize],
}

struct FocalPrepared {
    e: Matrix3<f64>,
    gens: [Matrix3<f64>; 5],
    f: f64,
}

#[inline]
fn focal_point(x: &Vector3<f64>, f: f64) -> Vector3<f64> {
    Vector3::new(x.x / f, x.y / f, 1.0)
}

impl LmProblem<6> for FocalProblem<'_> {
    type State = (Matrix3<f64>, Vector3<f64>, f64);
    type Prepared = FocalPrepared;

    fn prepare(&self, s: &Self::State) -> FocalPrepared {
        let (e, gens) = pose_generators(&s.0, &s.1);
        FocalPrepared { e, gens, f: s.2 }
    }
    fn n_robust(&self) -> usize {
        self.indices.len()
    }
    fn n_plain(&self) -> usize {
        0
    }
    fn residual(&self, p: &FocalPrepared, i: usize) -> f64 {
        let k = self.indices[i];
        let s = PixelScale::isotropic(p.f);
        signed_sampson(&p.e, &focal_point(&self.x1[k], p.f), &focal_point(&self.x2[k], p.f), &s, &s)
    }
    fn linearize(&self, p: &FocalPrepared, i: usize) -> (f64, SVector<f64, 6>) {
        let k = self.indices[i];
        let s = PixelScale::isotropic(p.f);
        let (y1, y2) = (focal_point(&self.x1[k], p.f), focal_point(&self.x2[k], p.f));
        let (r, j5) = sampson_jacobian::<5>(&p.e, &p.gens, &y1, &y2, &s, &s);
        let mut j = SVector::<f64, 6>::zeros();
        j.fixed_rows_mut::<5>(0).copy_from(&j5);
        let eps: f64 = 1e-6;
        let at = |f: f64| {
            let s = PixelScale::isotropic(f);
            signed_sampson(&p.e, &focal_point(&self.x1[k], f), &focal_point(&self.x2[k], f), &s, &s)
        };
        j[5] = (at(p.f * eps.exp()) - at(p.f * (-eps).exp())) / (2.0 * eps);
        (r, j)
    }
    fn retract(&self, s: &Self::State, dx: &SVector<f64, 6>) -> Self::State {
        let w = Vector3::new(dx[0], dx[1], dx[2]);
        let r = Rotation3::new(w).into_inner() * s.0;
        let (b0, b1) = tangent_basis(&s.1);
        let t = (s.1 + b0 * dx[3] + b1 * dx[4]).normalize();
        (r, t, s.2 * dx[5].exp())
    }
}

/// Refines `(R, t, f)` of a pair sharing one unknown focal length `f` on centred, scaled
/// pixel coordinates `x1`, `x2` (z = 1; the loss scale is in those units).
pub fn refine_shared_focal(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    f: f64,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    indices: &[usize],
    opts: &RefineOptions,
) -> (Matrix3<f64>, Vector3<f64>, f64, RefineStats) {
    let t0 = t.try_normalize(1e-300).unwrap_or_else(Vector3::z);
    if !opts.loss.check()
        || !(f > 0.0)
        || !f.is_finite()
        || indices.iter().any(|&i| i >= x1.len() || i >= x2.len())
    {
        return (*r, t0, f, RefineStats::default());
    }
    let problem = FocalProblem { x1, x2, indices };
    let ((r, t, f), stats) = levenberg_marquardt(&problem, (*r, t0, f), opts);
    (r, t, f, stats)
}
