//! The one LO-RANSAC loop of the robust estimators, with the problem as a parameter (the shape
//! of PoseLib's `ransac<Solver>`): sampling, the minimal models of each sample, their local
//! optimisation, the best model and adaptive stopping.

use super::{RansacOptions, RansacStats, Sampler, adaptive_iterations};

/// A problem of the loop: minimal models of `N` correspondences, their scores (lower is better)
/// and their local optimisation.
pub(super) trait Solver<const N: usize> {
    /// A model: a pose hypothesis and whatever else it holds (a focal length).
    type Model: Copy;

    /// Whether a minimal model is optimised when it beats the best *minimal* model so far
    /// (PoseLib's rule: new basins keep being explored), rather than the best model.
    const FROM_MINIMAL: bool;

    /// The model's score.
    fn score(model: &Self::Model) -> f64;

    /// The best model of the sample whose score is below `bail`, with its inlier count.
    fn minimal(&self, sample: &[usize; N], bail: f64) -> Option<(Self::Model, usize)>;

    /// The model locally optimised (refinements counted in `stats`), with its inlier count.
    fn optimise(
        &self,
        model: Self::Model,
        inliers: usize,
        stats: &mut RansacStats,
    ) -> (Self::Model, usize);
}

/// Runs the loop on `n` correspondences: iterations (counted in `stats`) until
/// `opts.max_iterations`, or past `opts.min_iterations` once the adaptive count of the best
/// model is reached. The best model and its inlier count, or `None` when no sample gave one.
pub(super) fn lo_ransac<const N: usize, S: Solver<N>>(
    solver: &S,
    sampler: &mut Sampler,
    n: usize,
    opts: &RansacOptions,
    stats: &mut RansacStats,
) -> Option<(S::Model, usize)> {
    let mut best: Option<(S::Model, usize)> = None;
    let mut best_minimal = f64::INFINITY;
    let mut dynamic_max = opts.max_iterations;
    let mut sample = [0usize; N];
    while stats.iterations < opts.max_iterations {
        if stats.iterations >= opts.min_iterations && stats.iterations >= dynamic_max {
            break;
        }
        stats.iterations += 1;
        sampler.sample(&mut sample);
        let bail = if S::FROM_MINIMAL {
            best_minimal
        } else {
            best.map_or(f64::INFINITY, |(m, _)| S::score(&m))
        };
        let Some((mut model, mut inliers)) = solver.minimal(&sample, bail) else {
            continue;
        };
        best_minimal = S::score(&model);
        if opts.local_optimisation {
            (model, inliers) = solver.optimise(model, inliers, stats);
        }
        if best.is_none_or(|(b, _)| S::score(&model) < S::score(&b)) {
            best = Some((model, inliers));
            dynamic_max = adaptive_iterations(inliers, n, N, opts);
        }
    }
    best
}
