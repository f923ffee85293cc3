//! Levenberg-Marquardt over a least-squares problem ([`LmProblem`]) with robust (IRLS)
//! weights, and the tangent basis of the unit sphere its translations move in.

use nalgebra::{SMatrix, SVector, Vector3};

use super::{RefineOptions, RefineStats, RobustLoss};

/// A least-squares problem with `D` parameters for [`levenberg_marquardt`].
pub(crate) trait LmProblem<const D: usize> {
    type State: Clone;
    type Prepared;
    fn prepare(&self, s: &Self::State) -> Self::Prepared;
    /// Residuals under the robust loss.
    fn n_robust(&self) -> usize;
    /// Plain squared residuals (a prior) after them.
    fn n_plain(&self) -> usize;
    fn residual(&self, p: &Self::Prepared, i: usize) -> f64;
    fn linearize(&self, p: &Self::Prepared, i: usize) -> (f64, SVector<f64, D>);
    fn retract(&self, s: &Self::State, dx: &SVector<f64, D>) -> Self::State;
}

fn cost<const D: usize, P: LmProblem<D>>(p: &P, prep: &P::Prepared, loss: &RobustLoss) -> f64 {
    let mut c = 0.0;
    for i in 0..p.n_robust() {
        let r = p.residual(prep, i);
        c += loss.rho(r * r);
    }
    for i in 0..p.n_plain() {
        let r = p.residual(prep, p.n_robust() + i);
        c += r * r;
    }
    c
}

/// Damped Gauss-Newton (IRLS weights) with cost-decrease acceptance.
pub(crate) fn levenberg_marquardt<const D: usize, P: LmProblem<D>>(
    problem: &P,
    mut state: P::State,
    opts: &RefineOptions,
) -> (P::State, RefineStats) {
    let loss = opts.loss;
    let mut prep = problem.prepare(&state);
    let mut current = cost(problem, &prep, &loss);
    let mut stats =
        RefineStats { initial_cost: current, final_cost: current, ..Default::default() };
    if !current.is_finite() {
        return (state, stats);
    }
    let mut lambda = 1e-3;
    let n = problem.n_robust() + problem.n_plain();
    'outer: while stats.iterations < opts.max_iterations {
        stats.iterations += 1;
        let mut h = SMatrix::<f64, D, D>::zeros();
        let mut g = SVector::<f64, D>::zeros();
        for i in 0..n {
            let (r, j) = problem.linearize(&prep, i);
            let w = if i < problem.n_robust() { loss.weight(r * r) } else { 1.0 };
            if w == 0.0 {
                continue;
            }
            h.syger(w, &j, &j, 1.0);
            g.axpy(w * r, &j, 1.0);
        }
        if g.amax() < opts.gradient_tolerance {
            stats.converged = true;
            break;
        }
        loop {
            let mut hd = h;
            for k in 0..D {
                hd[(k, k)] += lambda * h[(k, k)].max(1e-12);
            }
            // syger fills the lower triangle only.
            let hd =
                SMatrix::<f64, D, D>::from_fn(|a, b| if a >= b { hd[(a, b)] } else { hd[(b, a)] });
            let step = hd.cholesky().map(|c| -c.solve(&g));
            if let Some(dx) = step.filter(|dx| dx.iter().all(|v| v.is_finite())) {
                let trial = problem.retract(&state, &dx);
                let trial_prep = problem.prepare(&trial);
                let trial_cost = cost(problem, &trial_prep, &loss);
                if trial_cost < current {
                    state = trial;
                    prep = trial_prep;
                    let decrease = current - trial_cost;
                    current = trial_cost;
                    stats.accepted_steps += 1;
                    lambda = (lambda * 0.1).max(1e-10);
                    if dx.amax() < opts.step_tolerance || decrease <= 1e-15 * current {
                        stats.converged = true;
                        break 'outer;
                    }
                    break;
                }
            }
            lambda *= 10.0;
            if lambda > 1e10 {
                stats.converged = true;
                break 'outer;
            }
        }
    }
    stats.final_cost = current;
    (state, stats)
}

/// An orthonormal basis of the plane orthogonal to the unit vector `t`.
pub(crate) fn tangent_basis(t: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if t.x.abs() < 0.6 {
        Vector3::x()
    } else if t.y.abs() < 0.6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let b0 = t.cross(&a).normalize();
    let b1 = t.cross(&b0);
    (b0, b1)
}
