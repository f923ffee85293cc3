//! What a robust estimation reports beside its pose: where the pose came from
//! ([`PoseSource`]), what the homography guard concluded ([`Degeneracy`]) and its statistics
//! ([`RansacStats`]).

use crate::geometry::refine::RefineStats;

/// What the homography guard concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degeneracy {
    /// The inliers need the epipolar geometry: the pose is well determined.
    None,
    /// A homography explains the inliers but they have parallax: a dominant plane. The
    /// five-point pose is still valid (it has no planar degeneracy).
    Planar,
    /// The rotation alone explains the inliers: a pure rotation or a tiny baseline; the
    /// translation direction is not determined by the matches.
    PureRotation,
    /// The guard did not run (disabled or too few inliers).
    NotChecked,
}

impl Degeneracy {
    /// A short name ("none", "planar", "pure_rotation", "not_checked").
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Planar => "planar",
            Self::PureRotation => "pure_rotation",
            Self::NotChecked => "not_checked",
        }
    }
}

/// Where the returned pose came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// RANSAC (and refinement) on the matches.
    Ransac,
    /// Too few matches for RANSAC: the prior refined on the matches it kept.
    PriorRefined,
    /// No match was usable: the prior itself.
    Prior,
}

impl PoseSource {
    /// A short name ("ransac", "prior_refined", "prior").
    pub fn name(&self) -> &'static str {
        match self {
            Self::Ransac => "ransac",
            Self::PriorRefined => "prior_refined",
            Self::Prior => "prior",
        }
    }
}

/// Statistics of one robust estimation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacStats {
    /// Samples drawn.
    pub iterations: usize,
    /// Inliers of the returned pose (all correspondences, threshold `max_epipolar_error`).
    pub num_inliers: usize,
    /// `num_inliers` over the number of correspondences.
    pub inlier_ratio: f64,
    /// Local optimisations plus final refinements run.
    pub refinements: usize,
    /// MSAC score of the returned pose (pixels squared, prior penalty included).
    pub model_score: f64,
    /// Wall time, seconds.
    pub time_s: f64,
    /// Correspondences given.
    pub num_correspondences: usize,
    /// Correspondences left after the prior's filter (all without a prior).
    pub num_after_prior_filter: usize,
    /// The final refinement.
    pub refine: RefineStats,
    /// Share of inliers a homography explains (NaN when not checked).
    pub homography_inlier_ratio: f64,
    /// Share of inliers the rotation alone explains (NaN when not checked).
    pub rotation_only_ratio: f64,
    /// Median rotation-compensated parallax of the inliers, degrees (NaN when not checked).
    pub median_parallax_deg: f64,
    /// Standard deviation of the rotation along its worst-determined axis, degrees, from the
    /// inliers' Gauss-Newton covariance (NaN when not computed).
    pub rotation_sigma_deg: f64,
    /// The same for the translation direction: large where the matches barely constrain it.
    pub translation_sigma_deg: f64,
}

impl RansacStats {
    pub(super) fn new(n: usize) -> Self {
        Self {
            iterations: 0,
            num_inliers: 0,
            inlier_ratio: 0.0,
            refinements: 0,
            model_score: f64::INFINITY,
            time_s: 0.0,
            num_correspondences: n,
            num_after_prior_filter: n,
            refine: RefineStats::default(),
            homography_inlier_ratio: f64::NAN,
            rotation_only_ratio: f64::NAN,
            median_parallax_deg: f64::NAN,
            rotation_sigma_deg: f64::NAN,
            translation_sigma_deg: f64::NAN,
        }
    }
}
