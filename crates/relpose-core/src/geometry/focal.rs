//! Unknown shared focal length: the seven-point fundamental matrix (cubic in the pencil
//! parameter) and the focal length implied by a fundamental matrix of two views sharing
//! `K = diag(f, f, 1)` (principal point at the origin).
//!
//! With `E = K F K` (K symmetric) the trace constraint `2 E E^T E - tr(E E^T) E = 0`
//! becomes, after dividing by K on both sides and by `f^4`,
//! `2 F D F^T D F - tr(F D F^T D) F = 0` with `D = diag(1, 1, w)`, `w = 1 / f^2`: nine
//! quadratics in `w` with a common root (Kukelova et al.'s formulation of the Bougnoux /
//! Sturm focal recovery). We take the positive `w` minimising their sum of squares.
//! The focal length is not determined when the optical axes meet (e.g. a fixating or
//! turntable pair); [`shared_focal_from_fundamental`] then reports `None` or a poor value.

use nalgebra::{Matrix3, Vector3};

use super::essential::mat_from_row_major;
use super::poly;

/// Every fundamental matrix (up to 3, unit Frobenius norm) through seven correspondences
/// `x2^T F x1 = 0` (homogeneous points, any scale).
pub fn seven_point(x1: &[Vector3<f64>; 7], x2: &[Vector3<f64>; 7]) -> Vec<Matrix3<f64>> {
    let rows: [[f64; 9]; 7] = std::array::from_fn(|i| {
        let (a, b) = (&x1[i], &x2[i]);
        [
            b.x * a.x,
            b.x * a.y,
            b.x * a.z,
            b.y * a.x,
            b.y * a.y,
            b.y * a.z,
            b.z * a.x,
            b.z * a.y,
            b.z * a.z,
        ]
    });
    let basis = super::essential::null_space::<7, 2>(&rows);
    let f1 = mat_from_row_major(&basis[0]);
    let f2 = mat_from_row_major(&basis[1]);
    // det(f1 + l f2) is a cubic in l: interpolate it from four values.
    let d = |l: f64| (f1 + f2 * l).determinant();
    let (dm1, d0, d1, d2) = (d(-1.0), d(0.0), d(1.0), d(2.0));
    // p(l) = c0 + c1 l + c2 l^2 + c3 l^3 from p(-1), p(0), p(1), p(2):
    //   p(1) + p(-1) = 2 c0 + 2 c2,  p(1) - p(-1) = 2 c1 + 2 c3,
    //   p(2) = c0 + 2 c1 + 4 c2 + 8 c3.
    let c0 = d0;
    let c2 = 0.5 * (d1 + dm1) - d0;
    let s = 0.5 * (d1 - dm1); // c1 + c3
    let c3 = (d2 - c0 - 4.0 * c2 - 2.0 * s) / 6.0;
    let c1 = s - c3;
    let mut out = Vec::with_capacity(3);
    for l in poly::real_roots(&[c0, c1, c2, c3]) {
        let f = f1 + f2 * l;
        let n = f.norm();
        if n > 0.0 && n.is_finite() {
            out.push(f / n);
        }
    }
    out
}

/// The focal length `f` (in the units of the points that gave `F`, principal point at the
/// origin) of two views sharing `K = diag(f, f, 1)`, or `None` when no positive `1 / f^2`
/// fits.
pub fn shared_focal_from_fundamental(f: &Matrix3<f64>) -> Option<f64> {
    let n = f.norm();
    if !(n > 0.0) || !n.is_finite() {
        return None;
    }
    let f = f / n;
    let q = |w: f64| {
        let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, w));
        let fd = f * d;
        let m = fd * f.transpose() * d;
        m * f * 2.0 - f * m.trace()
    };
    let (q0, qp, qm) = (q(0.0), q(1.0), q(-1.0));
    // Each entry a w^2 + b w + c; minimise sum (a w^2 + b w + c)^2.
    let mut cubic = [0.0f64; 4];
    let mut coeffs = [(0.0, 0.0, 0.0); 9];
    for k in 0..9 {
        let c = q0[k];
        let a = 0.5 * (qp[k] + qm[k]) - c;
        let b = 0.5 * (qp[k] - qm[k]);
        coeffs[k] = (a, b, c);
        cubic[3] += 2.0 * a * a;
        cubic[2] += 3.0 * a * b;
        cubic[1] += b * b + 2.0 * a * c;
        cubic[0] += b * c;
    }
    let objective =
        |w: f64| coeffs.iter().map(|(a, b, c)| (a * w * w + b * w + c).powi(2)).sum::<f64>();
    poly::real_roots(&cubic)
        .into_iter()
        .filter(|w| *w > 0.0 && w.is_finite())
        .min_by(|a, b| objective(*a).total_cmp(&objective(*b)))
        .map(|w| 1.0 / w.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testdata::random_scene;

    #[test]
    fn seven_point_and_focal_recovery_are_exact() {
        let mut worst_f = 0.0f64;
        let mut worst_fm = 0.0f64;
        for seed in 0..300u64 {
            // Optical axes that do not meet (when they meet, e.g. a fixating pair, the
            // focal length is not determined by F).
            let scene = random_scene(seed, 7, 3, 0.0, 0.0);
            let k = scene.k1;
            let f_true = k[(0, 0)];
            // Pixels of both views with K1 (shared camera), centred at the principal
            // point and scaled by 1/1000.
            // Square pixels for a shared diag(f, f, 1).
            let mut ks = k;
            ks[(1, 1)] = ks[(0, 0)];
            let pix_s = |y: &Vector3<f64>| {
                let p = ks * y;
                Vector3::new(
                    (p.x / p.z - k[(0, 2)]) / 1000.0,
                    (p.y / p.z - k[(1, 2)]) / 1000.0,
                    1.0,
                )
            };
            let x1: [Vector3<f64>; 7] = std::array::from_fn(|i| pix_s(&scene.y1[i]));
            let x2: [Vector3<f64>; 7] = std::array::from_fn(|i| pix_s(&scene.y2[i]));
            let fs = seven_point(&x1, &x2);
            assert!(!fs.is_empty() && fs.len() <= 3);
            let kk =
                Matrix3::new(f_true / 1000.0, 0.0, 0.0, 0.0, f_true / 1000.0, 0.0, 0.0, 0.0, 1.0);
            let kinv = kk.try_inverse().unwrap();
            let truth =
                kinv * super::super::essential::essential_from_pose(&scene.r, &scene.t) * kinv;
            let truth = truth / truth.norm();
            let best = fs
                .iter()
                .map(|f| (f - truth).norm().min((f + truth).norm()))
                .fold(f64::INFINITY, f64::min);
            worst_fm = worst_fm.max(best);
            let fbest = fs
                .iter()
                .min_by(|a, b| {
                    let da = (*a - truth).norm().min((*a + truth).norm());
                    let db = (*b - truth).norm().min((*b + truth).norm());
                    da.total_cmp(&db)
                })
                .unwrap();
            let focal = shared_focal_from_fundamental(fbest).unwrap() * 1000.0;
            worst_f = worst_f.max((focal / f_true - 1.0).abs());
        }
        assert!(worst_fm < 1e-9, "F error {worst_fm:e}");
        assert!(worst_f < 1e-6, "focal relative error {worst_f:e}");
    }
}
