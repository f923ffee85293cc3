//! [`RansacOptions`], the options of the robust estimators.

use crate::geometry::SolveError;
use crate::geometry::refine::RefineOptions;

/// Options of the robust estimators (defaults follow PoseLib's `RansacOptions`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacOptions {
    /// Inlier threshold on the Sampson error, pixels.
    pub max_epipolar_error: f64,
    /// At most this many samples.
    pub max_iterations: usize,
    /// At least this many samples.
    pub min_iterations: usize,
    /// Wanted probability of drawing one all-inlier sample.
    pub success_probability: f64,
    /// The adaptive sample count is multiplied by this (PoseLib's `dyn_num_trials_mult`).
    pub iterations_multiplier: f64,
    /// Seed of the sampler (same seed, same input: same result).
    pub seed: u64,
    /// Locally optimise each new best hypothesis.
    pub local_optimisation: bool,
    /// Levenberg-Marquardt iterations of one local optimisation.
    pub lo_iterations: usize,
    /// Use PROSAC ordering when scores are given.
    pub progressive_sampling: bool,
    /// Refine the best model on its inliers at the end.
    pub final_refinement: bool,
    /// The final refinement's options (loss scale in pixels).
    pub refine: RefineOptions,
    /// Run the homography / pure-rotation guard on the result.
    pub check_degeneracy: bool,
    /// With a prior: fewer RANSAC inliers than this and the prior is refined instead.
    pub min_inliers: usize,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            max_epipolar_error: 1.0,
            max_iterations: 100_000,
            min_iterations: 1000,
            success_probability: 0.9999,
            iterations_multiplier: 3.0,
            seed: 0,
            local_optimisation: true,
            lo_iterations: 25,
            progressive_sampling: true,
            final_refinement: true,
            refine: RefineOptions::default(),
            check_degeneracy: true,
            min_inliers: 5,
        }
    }
}

impl RansacOptions {
    pub(super) fn check(&self) -> Result<(), SolveError> {
        let bad = |name, value: f64, reason| Err(SolveError::InvalidOption { name, value, reason });
        if !(self.max_epipolar_error > 0.0) || !self.max_epipolar_error.is_finite() {
            return bad(
                "max_epipolar_error",
                self.max_epipolar_error,
                "must be a positive number of pixels",
            );
        }
        if !(self.success_probability > 0.0 && self.success_probability < 1.0) {
            return bad("success_probability", self.success_probability, "must be in (0, 1)");
        }
        if !(self.iterations_multiplier > 0.0) || !self.iterations_multiplier.is_finite() {
            return bad("iterations_multiplier", self.iterations_multiplier, "must be positive");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, "must be at least 1");
        }
        Ok(())
    }
}
