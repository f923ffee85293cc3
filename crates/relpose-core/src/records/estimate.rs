//! [`EstimateRecord`], one estimate record, how it is made from an estimate on a pair, and its
//! check.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::fields::{boolean, check_angle, check_intrinsics, check_unit, entry_location, seq};
use super::{PairRecord, RecordsError};
use crate::metrics::{self, FAILURE_ERROR_DEG};
use crate::pose::RelativePose;

/// One estimate record (`relpose eval`, `relpose infer --pairs`, the Python baselines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateRecord {
    /// The method, e.g. `cnn:default`.
    pub method: String,
    /// As in the pair list.
    #[serde(default)]
    pub id_a: Option<String>,
    /// As in the pair list.
    #[serde(default)]
    pub id_b: Option<String>,
    /// As in the pair list.
    #[serde(default)]
    pub image_a: Option<String>,
    /// As in the pair list.
    #[serde(default)]
    pub image_b: Option<String>,
    /// Estimated rotation (w, x, y, z); null when the method found no pose.
    #[serde(default, serialize_with = "seq")]
    pub q: Option<[f64; 4]>,
    /// Estimated unit translation; null when the method found no pose.
    #[serde(default, serialize_with = "seq")]
    pub t: Option<[f64; 3]>,
    /// Ground-truth rotation, when known.
    #[serde(default, serialize_with = "seq")]
    pub q_gt: Option<[f64; 4]>,
    /// Ground-truth translation, when known.
    #[serde(default, serialize_with = "seq")]
    pub t_gt: Option<[f64; 3]>,
    /// Rotation error in degrees (180 for a failure), when the ground truth is known.
    #[serde(default)]
    pub roe_deg: Option<f64>,
    /// Translation angle error in degrees (180 for a failure), when the ground truth is known.
    #[serde(default)]
    pub rte_deg: Option<f64>,
    /// The method found no pose.
    #[serde(deserialize_with = "boolean")]
    pub failed: bool,
    /// Inlier count of feature-based methods.
    #[serde(default)]
    pub inliers: Option<u64>,
    /// Wall time spent on this pair, ms.
    #[serde(default)]
    pub time_ms: f64,
    /// `features` / `two-stage`: where the pose came from (`matches` or `cnn`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The probability that the pose is within 10 degrees, in [0, 1] (docs/FORMATS.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// `features` / `two-stage`: the intrinsics used (`pair_list`, `given`, `shared_focal`,
    /// `none`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<String>,
    /// `features` / `two-stage`, a pose from matches: the K it was solved with for image a,
    /// 3x3 row-major as in pair lists (without intrinsics: the focal length the solver
    /// settled on, at the image centre).
    #[serde(default, skip_serializing_if = "Option::is_none", serialize_with = "seq")]
    pub k_a: Option<[f64; 9]>,
    /// The same for image b.
    #[serde(default, skip_serializing_if = "Option::is_none", serialize_with = "seq")]
    pub k_b: Option<[f64; 9]>,
    /// `features` / `two-stage`, a pose from matches: what the matches leave undetermined
    /// (`none`, `planar`, `pure_rotation`, `focal_unknown`, `not_checked`; docs/FORMATS.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub degeneracy: Option<String>,
    /// `features` / `two-stage`: putative matches of the solved set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matches: Option<u64>,
    /// `features` / `two-stage` with LighterGlue: the mean matching probability over the
    /// inliers of the pose from matches.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub match_score: Option<f64>,
    /// `two-stage`, a pose from matches: the angle between its rotation and the CNN's, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cnn_deg: Option<f64>,
    /// `features` / `two-stage`, a pose from matches: its inliers' median
    /// rotation-compensated parallax, degrees (near 0: the translation is barely determined).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parallax_deg: Option<f64>,
    /// `features` / `two-stage`, a pose from matches: the standard deviation of its rotation
    /// along the worst-determined axis, degrees (the inliers' Gauss-Newton covariance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_sigma_deg: Option<f64>,
    /// The same for its translation direction, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_sigma_deg: Option<f64>,
}

impl EstimateRecord {
    /// The record of `method`'s estimate (or failure, `None`) on `pair`, with errors when the
    /// pair has a ground truth (a valid one, as [`read_pairs`] guarantees).
    ///
    /// [`read_pairs`]: super::read_pairs
    pub fn new(
        method: &str,
        pair: &PairRecord,
        estimate: Option<&RelativePose>,
        time_ms: f64,
    ) -> Self {
        Self::from_q_t(method, pair, estimate.map(|p| (p.q_wxyz(), p.t())), time_ms)
    }

    /// [`EstimateRecord::new`] for an estimate given as its `q` (w, x, y, z) and `t`, kept as
    /// given (the Python baselines' poses, already normalised by the core, are recorded
    /// bit for bit). They must be a valid pose ([`RelativePose::from_raw`] accepts them).
    pub fn from_q_t(
        method: &str,
        pair: &PairRecord,
        estimate: Option<([f64; 4], [f64; 3])>,
        time_ms: f64,
    ) -> Self {
        let (q, t) = match estimate {
            Some((q, t)) => (Some(q), Some(t)),
            None => (None, None),
        };
        // An estimate is always a valid pose, so an error here is an invalid ground truth:
        // it is left unscored (never scored as a failure), and writing the record refuses it
        // ([`write_estimates`] checks every record). [`read_pairs`] rejects such pairs.
        let (roe_deg, rte_deg) = match (pair.q, pair.t, q, t) {
            (Some(qg), Some(tg), Some(q), Some(t)) => (
                metrics::rotation_error_deg(q, qg).ok(),
                metrics::translation_angle_error_deg(t, tg).ok(),
            ),
            (Some(_), Some(_), _, _) => (Some(FAILURE_ERROR_DEG), Some(FAILURE_ERROR_DEG)),
            _ => (None, None),
        };
        Self {
            method: method.to_owned(),
            id_a: pair.id_a.clone(),
            id_b: pair.id_b.clone(),
            image_a: pair.image_a.clone(),
            image_b: pair.image_b.clone(),
            q,
            t,
            q_gt: pair.q,
            t_gt: pair.t,
            roe_deg,
            rte_deg,
            failed: q.is_none(),
            inliers: None,
            time_ms,
            source: None,
            confidence: None,
            intrinsics: None,
            k_a: None,
            k_b: None,
            degeneracy: None,
            matches: None,
            match_score: None,
            cnn_deg: None,
            parallax_deg: None,
            rotation_sigma_deg: None,
            translation_sigma_deg: None,
        }
    }

    /// ROE with failures as 180 degrees; `None` without ground truth.
    pub fn roe_or_failure(&self) -> Option<f64> {
        if self.failed && self.q_gt.is_some() { Some(FAILURE_ERROR_DEG) } else { self.roe_deg }
    }

    /// RTE with failures as 180 degrees; `None` without ground truth.
    pub fn rte_or_failure(&self) -> Option<f64> {
        if self.failed && self.t_gt.is_some() { Some(FAILURE_ERROR_DEG) } else { self.rte_deg }
    }
}

impl EstimateRecord {
    /// Checks a record: estimate and ground truth normalisable where given, errors in
    /// [0, 180], a finite non-negative time, an estimate unless `failed`, and errors where
    /// the ground truth is known. The error says which field is wrong.
    pub fn check(&self) -> Result<(), String> {
        check_unit("q", "quaternion", &self.q)?;
        check_unit("t", "translation direction", &self.t)?;
        check_unit("q_gt", "quaternion", &self.q_gt)?;
        check_unit("t_gt", "translation direction", &self.t_gt)?;
        check_angle("roe_deg", self.roe_deg)?;
        check_angle("rte_deg", self.rte_deg)?;
        if !(self.time_ms.is_finite() && self.time_ms >= 0.0) {
            return Err(format!("time_ms {} is not a finite duration", self.time_ms));
        }
        if let Some(c) = self.confidence
            && !(0.0..=1.0).contains(&c)
        {
            return Err(format!("confidence {c} is not in [0, 1]"));
        }
        if let Some(p) = self.match_score
            && !(0.0..=1.0).contains(&p)
        {
            return Err(format!("match_score {p} is not in [0, 1]"));
        }
        check_angle("cnn_deg", self.cnn_deg)?;
        check_angle("parallax_deg", self.parallax_deg)?;
        check_angle("rotation_sigma_deg", self.rotation_sigma_deg)?;
        check_angle("translation_sigma_deg", self.translation_sigma_deg)?;
        check_intrinsics(&self.k_a, &self.k_b)?;
        if let Some(d) = &self.degeneracy
            && crate::pose::PoseDegeneracy::from_name(d).is_none()
        {
            return Err(format!(
                "degeneracy '{d}' is not one of none, planar, pure_rotation, focal_unknown, \
                 not_checked"
            ));
        }
        if !self.failed && (self.q.is_none() || self.t.is_none()) {
            return Err("failed is false but q or t is null".into());
        }
        if !self.failed
            && self.q_gt.is_some()
            && self.t_gt.is_some()
            && (self.roe_deg.is_none() || self.rte_deg.is_none())
        {
            return Err("has q_gt and t_gt but roe_deg or rte_deg is null".into());
        }
        Ok(())
    }
}

/// Checks every record with [`EstimateRecord::check`], naming the first bad one.
pub(super) fn check_estimates(path: &Path, records: &[EstimateRecord]) -> Result<(), RecordsError> {
    for (i, r) in records.iter().enumerate() {
        r.check().map_err(|message| RecordsError::Invalid {
            path: path.to_path_buf(),
            location: entry_location(i, &r.id_a, &r.id_b),
            message,
        })?;
    }
    Ok(())
}
