//! A pose prior: any [`RelativePose`] (e.g. the CNN's estimate) with an angular
//! uncertainty. It (a) filters matches by its epipolar geometry with a wide threshold, (b)
//! penalises hypotheses far from it, and (c) is the starting point of the refinement when
//! too few matches remain for RANSAC.

use nalgebra::{Matrix3, Vector3};

use super::SolveError;
use super::refine::PriorTerm;
use crate::RelativePose;

/// A relative pose with an angular uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePrior {
    /// The prior pose (camera 1 to camera 2).
    pub pose: RelativePose,
    /// One standard deviation of its rotation and translation-direction errors, degrees.
    pub sigma_deg: f64,
    /// Matches farther than `filter_sigmas * sigma` (plus the inlier threshold) from the
    /// prior's epipolar planes are dropped before RANSAC (0 disables the filter).
    pub filter_sigmas: f64,
    /// Weight of the penalty `weight * threshold^2 * (dR^2 + dt^2) / sigma^2` added to each
    /// hypothesis' MSAC score and to the refinement's cost (0 disables it).
    pub weight: f64,
}

impl PosePrior {
    /// A prior with the default filter (3 sigma) and weight (1).
    pub fn new(pose: RelativePose, sigma_deg: f64) -> Self {
        Self { pose, sigma_deg, filter_sigmas: 3.0, weight: 1.0 }
    }

    /// Checks the numbers.
    pub fn check(&self) -> Result<(), SolveError> {
        if !(self.sigma_deg > 0.0) || !self.sigma_deg.is_finite() {
            return Err(SolveError::InvalidOption {
                name: "prior sigma_deg",
                value: self.sigma_deg,
                reason: "must be a positive number of degrees",
            });
        }
        if !(self.filter_sigmas >= 0.0) || !self.filter_sigmas.is_finite() {
            return Err(SolveError::InvalidOption {
                name: "prior filter_sigmas",
                value: self.filter_sigmas,
                reason: "must be >= 0",
            });
        }
        if !(self.weight >= 0.0) || !self.weight.is_finite() {
            return Err(SolveError::InvalidOption {
                name: "prior weight",
                value: self.weight,
                reason: "must be >= 0",
            });
        }
        Ok(())
    }

    /// The prior rotation matrix.
    pub fn r(&self) -> Matrix3<f64> {
        self.pose.rotation_matrix()
    }

    /// The prior unit translation.
    pub fn t(&self) -> Vector3<f64> {
        self.pose.direction.into_inner()
    }

    fn sigma_rad(&self) -> f64 {
        self.sigma_deg.to_radians()
    }

    /// The angle (radians) of a correspondence's bearing in image 2 from the prior's
    /// epipolar plane of its bearing in image 1. Points at the prior's epipole have none
    /// (0).
    pub fn epipolar_angle(&self, y1: &Vector3<f64>, y2: &Vector3<f64>) -> f64 {
        let n = self.t().cross(&(self.r() * y1));
        let (nn, bn) = (n.norm(), y2.norm());
        if nn < 1e-12 || bn == 0.0 {
            return 0.0;
        }
        (n.dot(y2) / (nn * bn)).abs().min(1.0).asin()
    }

    /// Indices of the correspondences the prior keeps (all when the filter is off), given
    /// the inlier threshold as an angle (radians).
    pub fn filter(
        &self,
        y1: &[Vector3<f64>],
        y2: &[Vector3<f64>],
        threshold_rad: f64,
    ) -> Vec<usize> {
        if self.filter_sigmas == 0.0 {
            return (0..y1.len()).collect();
        }
        let r = self.r();
        let t = self.t();
        let limit = (self.filter_sigmas * self.sigma_rad() + threshold_rad)
            .min(std::f64::consts::FRAC_PI_2);
        let sin_limit = limit.sin();
        (0..y1.len())
            .filter(|&i| {
                let n = t.cross(&(r * y1[i]));
                let (nn, bn) = (n.norm(), y2[i].norm());
                nn < 1e-12 || bn == 0.0 || n.dot(&y2[i]).abs() <= sin_limit * nn * bn
            })
            .collect()
    }

    /// The squared angular distance (radians^2) of a hypothesis from the prior: rotation
    /// angle squared plus translation angle squared.
    pub fn distance_sq(&self, r: &Matrix3<f64>, t: &Vector3<f64>) -> f64 {
        let dr = (((r * self.r().transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
        let dt = t.normalize().dot(&self.t()).clamp(-1.0, 1.0).acos();
        dr * dr + dt * dt
    }

    /// The MSAC penalty of a hypothesis, in the score's units (pixels squared) for an inlier
    /// threshold `threshold_px`.
    pub fn penalty(&self, r: &Matrix3<f64>, t: &Vector3<f64>, threshold_px: f64) -> f64 {
        if self.weight == 0.0 {
            return 0.0;
        }
        let s = self.sigma_rad();
        self.weight * threshold_px * threshold_px * self.distance_sq(r, t) / (s * s)
    }

    /// The refinement's prior residuals for an inlier threshold `threshold_px`.
    pub fn term(&self, threshold_px: f64) -> Option<PriorTerm> {
        (self.weight > 0.0).then(|| PriorTerm {
            r: self.r(),
            t: self.t(),
            scale: self.weight.sqrt() * threshold_px / self.sigma_rad(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testdata::random_scene;
    use nalgebra::{Rotation3, UnitQuaternion};

    #[test]
    fn the_filter_keeps_true_matches_and_drops_most_outliers() {
        let scene = random_scene(8, 400, 2, 0.5, 0.5);
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(scene.r));
        let truth = RelativePose::new(q, &scene.t).unwrap();
        // A prior 2 degrees off.
        let off = UnitQuaternion::from_euler_angles(0.02, -0.02, 0.01) * truth.rotation;
        let prior = PosePrior::new(RelativePose::new(off, &truth.direction).unwrap(), 2.0);
        let kept = prior.filter(&scene.y1, &scene.y2, 1.0 / scene.k1[(0, 0)]);
        let kept_inliers = kept.iter().filter(|&&i| scene.inlier[i]).count();
        let inliers = scene.inlier.iter().filter(|&&b| b).count();
        let kept_outliers = kept.len() - kept_inliers;
        assert_eq!(kept_inliers, inliers);
        assert!(kept_outliers * 3 < (400 - inliers), "{kept_outliers}");
        assert!(prior.penalty(&scene.r, &scene.t, 1.0) > 0.0);
        assert!(prior.distance_sq(&prior.r(), &prior.t()) < 1e-12);
        assert!(PosePrior::new(truth, 0.0).check().is_err());
    }
}
