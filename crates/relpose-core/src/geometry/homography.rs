//! Homographies (`y2 ~ H y1`, normalised DLT) and the guard that reports a pair whose
//! inliers are explained by a homography: a pure rotation or a tiny baseline (translation
//! direction unreliable) or a dominant plane (pose fine, the five-point solver handles it).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::PixelScale;
use crate::rng::Rng;

fn dlt_rows(a: &Vector3<f64>, b: &Vector3<f64>) -> [SVector<f64, 9>; 2] {
    // b x (H a) = 0: two independent rows.
    let (x, y, w) = (a.x, a.y, a.z);
    let (u, v, s) = (b.x, b.y, b.z);
    [
        SVector::<f64, 9>::from_column_slice(&[
            0.0,
            0.0,
            0.0,
            -s * x,
            -s * y,
            -s * w,
            v * x,
            v * y,
            v * w,
        ]),
        SVector::<f64, 9>::from_column_slice(&[
            s * x,
            s * y,
            s * w,
            0.0,
            0.0,
            0.0,
            -u * x,
            -u * y,
            -u * w,
        ]),
    ]
}

fn similarity(points: &[&Vector3<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let (mut cx, mut cy) = (0.0, 0.0);
    for p in points {
        cx += p.x / p.z;
        cy += p.y / p.z;
    }
    cx /= n;
    cy /= n;
    let d = points
        .iter()
        .map(|p| ((p.x / p.z - cx).powi(2) + (p.y / p.z - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if !(d > 1e-300) || !d.is_finite() {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / d;
    Some(Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0))
}

/// The homography `y2 ~ H y1` of four or more correspondences (normalised DLT, least
/// squares for more than four), unit Frobenius norm; `None` when degenerate.
pub fn fit_homography(x1: &[&Vector3<f64>], x2: &[&Vector3<f64>]) -> Option<Matrix3<f64>> {
    if x1.len() < 4 || x1.len() != x2.len() {
        return None;
    }
    let t1 = similarity(x1)?;
    let t2 = similarity(x2)?;
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (a, b) in x1.iter().zip(x2) {
        for row in dlt_rows(&(t1 * (*a / a.z)), &(t2 * (*b / b.z))) {
            ata += row * row.transpose();
        }
    }
    if ata.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let eig = ata.symmetric_eigen();
    let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eig.eigenvectors.column(imin);
    let hn = Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]);
    let h = t2.try_inverse()? * hn * t1;
    let n = h.norm();
    (n > 0.0 && n.is_finite()).then(|| h / n)
}

/// The squared transfer error `|pi(H y1) - y2|^2` of a correspondence in pixels of view 2.
#[inline]
pub fn transfer_error_sq(
    h: &Matrix3<f64>,
    y1: &Vector3<f64>,
    y2: &Vector3<f64>,
    s2: &PixelScale,
) -> f64 {
    let p = h * y1;
    if p.z.abs() < 1e-300 {
        return f64::INFINITY;
    }
    let d = Vector3::new(p.x / p.z - y2.x / y2.z, p.y / p.z - y2.y / y2.z, 0.0);
    // Pixels of view 2: K2's 2x2 block maps normalised offsets to pixels: (fx dx + s dy, fy dy).
    let (a, b, c) = (s2.a, s2.b, s2.c);
    // K's block is the inverse transpose of [[a, 0], [b, c]]: [[1/a, -b/(a c)], [0, 1/c]].
    let du = d.x / a - b / (a * c) * d.y;
    let dv = d.y / c;
    du * du + dv * dv
}

/// What the homography guard found among the inliers of an essential matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyCheck {
    /// Share of the epipolar inliers that a homography also explains (within threshold).
    pub homography_inlier_ratio: f64,
    /// Median rotation-compensated parallax of the epipolar inliers, degrees: the angle
    /// between `R y1` and `y2`. Near zero means a pure rotation or tiny baseline.
    pub median_parallax_deg: f64,
}

/// Fits a homography to the correspondences `indices` with a small seeded RANSAC (4-point
/// samples, then a least-squares refit) and measures the rotation-compensated parallax
/// under `r`.
#[allow(clippy::too_many_arguments)]
pub fn check_homography(
    y1: &[Vector3<f64>],
    y2: &[Vector3<f64>],
    s2: &PixelScale,
    indices: &[usize],
    r: &Matrix3<f64>,
    threshold_px: f64,
    max_iterations: usize,
    seed: u64,
) -> HomographyCheck {
    let mut parallax: Vec<f64> = indices
        .iter()
        .map(|&i| {
            let a = (r * y1[i]).normalize();
            let b = y2[i].normalize();
            a.cross(&b).norm().atan2(a.dot(&b)).to_degrees()
        })
        .collect();
    let median_parallax_deg = if parallax.is_empty() {
        0.0
    } else {
        let mid = parallax.len() / 2;
        *parallax.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let n = indices.len();
    if n < 4 {
        return HomographyCheck { homography_inlier_ratio: 1.0, median_parallax_deg };
    }
    let tau2 = threshold_px * threshold_px;
    let mut rng = Rng::new(seed, 0x4057);
    let count = |h: &Matrix3<f64>| {
        indices.iter().filter(|&&i| transfer_error_sq(h, &y1[i], &y2[i], s2) < tau2).count()
    };
    let mut best: Option<(Matrix3<f64>, usize)> = None;
    let mut needed = max_iterations;
    let mut it = 0;
    while it < needed.min(max_iterations) {
        it += 1;
        let mut pick = [0usize; 4];
        let mut k = 0;
        while k < 4 {
            let c = indices[rng.below(n)];
            if !pick[..k].contains(&c) {
                pick[k] = c;
                k += 1;
            }
        }
        let a: Vec<&Vector3<f64>> = pick.iter().map(|&i| &y1[i]).collect();
        let b: Vec<&Vector3<f64>> = pick.iter().map(|&i| &y2[i]).collect();
        let Some(h) = fit_homography(&a, &b) else {
            continue;
        };
        let c = count(&h);
        if best.is_none_or(|(_, bc)| c > bc) {
            best = Some((h, c));
            let w = c as f64 / n as f64;
            needed = if w >= 1.0 {
                0
            } else {
                (((1.0 - 0.999f64).ln() / (1.0 - w.powi(4)).ln()).ceil() as usize).max(20)
            };
        }
    }
    let mut inliers = best.map_or(0, |(_, c)| c);
    if let Some((h, _)) = best {
        let sel: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|&i| transfer_error_sq(&h, &y1[i], &y2[i], s2) < tau2)
            .collect();
        let a: Vec<&Vector3<f64>> = sel.iter().map(|&i| &y1[i]).collect();
        let b: Vec<&Vector3<f64>> = sel.iter().map(|&i| &y2[i]).collect();
        if let Some(h2) = fit_homography(&a, &b) {
            inliers = inliers.max(count(&h2));
        }
    }
    HomographyCheck { homography_inlier_ratio: inliers as f64 / n as f64, median_parallax_deg }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testdata::random_rotation;

    #[test]
    fn a_pure_rotation_is_a_homography_with_no_parallax() {
        let mut rng = Rng::new(3, 3);
        let r = random_rotation(&mut rng, 0.3).into_inner();
        let y1: Vec<Vector3<f64>> = (0..100)
            .map(|_| Vector3::new(rng.range(-0.4, 0.4), rng.range(-0.3, 0.3), 1.0))
            .collect();
        let y2: Vec<Vector3<f64>> = y1
            .iter()
            .map(|y| {
                let p = r * y;
                p / p.z
            })
            .collect();
        let idx: Vec<usize> = (0..100).collect();
        let s = PixelScale::isotropic(800.0);
        let check = check_homography(&y1, &y2, &s, &idx, &r, 1.0, 200, 0);
        assert!(check.homography_inlier_ratio > 0.99);
        assert!(check.median_parallax_deg < 1e-6);
        let h =
            fit_homography(&y1.iter().collect::<Vec<_>>(), &y2.iter().collect::<Vec<_>>()).unwrap();
        let h = h / h[(2, 2)] * r[(2, 2)];
        assert!((h - r).norm() < 1e-8 * r.norm().max(1.0) * 10.0 || (h + r).norm() < 1e-7);
    }
}
