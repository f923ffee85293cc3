//! A calibrated hypothesis ([`Hypothesis`]) and the choice among the factorisations of its
//! essential matrix by cheirality.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::essential;

/// Re-picks, among `(R, t)`, `(R, -t)` and the twisted pair, the factorisation of the same
/// essential matrix with the most of the correspondences `idx` (at most 500 of them) in
/// front of both cameras: the Sampson cost cannot tell them apart, so a refinement may wander
/// from one to another. Ties keep `(R, t)`.
pub(super) fn fix_cheirality(
    r: Matrix3<f64>,
    t: Vector3<f64>,
    y1: &[Vector3<f64>],
    y2: &[Vector3<f64>],
    idx: &[usize],
) -> (Matrix3<f64>, Vector3<f64>) {
    let twisted = (t * t.transpose() * 2.0 - Matrix3::identity()) * r;
    let step = idx.len().div_ceil(500).max(1);
    let count = |r: &Matrix3<f64>, t: &Vector3<f64>| {
        idx.iter().step_by(step).filter(|&&i| essential::in_front(r, t, &y1[i], &y2[i])).count()
    };
    let mut best = ((r, t), count(&r, &t));
    for cand in [(r, -t), (twisted, t), (twisted, -t)] {
        let c = count(&cand.0, &cand.1);
        if c > best.1 {
            best = (cand, c);
        }
    }
    best.0
}

/// A calibrated hypothesis: pose and its essential matrix.
#[derive(Clone, Copy)]
pub(super) struct Hypothesis {
    pub(super) r: Matrix3<f64>,
    pub(super) t: Vector3<f64>,
    pub(super) score: f64,
}
