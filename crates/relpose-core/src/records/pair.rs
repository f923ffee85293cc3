//! [`PairRecord`], one entry of a pair list, and its check.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::fields::{check_angle, check_intrinsics, check_unit, seq};

/// One entry of a pair list (`relpose pairs`). Every field is optional when reading, so that
/// hand-written lists of just `image_a`/`image_b` work too.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PairRecord {
    /// Scene name.
    pub scene: Option<String>,
    /// View index of image a in the scene.
    pub index_a: Option<usize>,
    /// View index of image b in the scene.
    pub index_b: Option<usize>,
    /// View id of image a.
    pub id_a: Option<String>,
    /// View id of image b.
    pub id_b: Option<String>,
    /// Path of image a (relative paths are relative to an images folder or the list's folder).
    pub image_a: Option<String>,
    /// Path of image b.
    pub image_b: Option<String>,
    /// Size [w, h] the intrinsics of a are for.
    #[serde(serialize_with = "seq")]
    pub size_a: Option<[u32; 2]>,
    /// Size [w, h] the intrinsics of b are for.
    #[serde(serialize_with = "seq")]
    pub size_b: Option<[u32; 2]>,
    /// Intrinsics of a, row-major.
    #[serde(serialize_with = "seq")]
    pub k_a: Option<[f64; 9]>,
    /// Intrinsics of b, row-major.
    #[serde(serialize_with = "seq")]
    pub k_b: Option<[f64; 9]>,
    /// Ground-truth rotation (w, x, y, z), camera a -> camera b.
    #[serde(serialize_with = "seq")]
    pub q: Option<[f64; 4]>,
    /// Ground-truth unit translation direction.
    #[serde(serialize_with = "seq")]
    pub t: Option<[f64; 3]>,
    /// Frustum overlap in [0, 1].
    pub overlap: Option<f64>,
    /// Distance between the camera centres.
    pub baseline: Option<f64>,
    /// Angle between the optical axes, degrees.
    pub axis_angle_deg: Option<f64>,
}

impl PairRecord {
    /// Checks the values a pair list may hold: the ground truth `q` (a nonzero quaternion)
    /// and `t` (a nonzero direction), finite intrinsics, positive sizes, an overlap in [0, 1],
    /// a finite non-negative baseline and axis angle. The error says which field is wrong.
    pub fn check(&self) -> Result<(), String> {
        check_unit("q", "quaternion", &self.q)?;
        check_unit("t", "translation direction", &self.t)?;
        if let (Some(a), Some(b)) = (self.index_a, self.index_b)
            && a == b
            && self.image_a == self.image_b
        {
            return Err(format!(
                "index_a and index_b are both {a}: a pair of one view with itself"
            ));
        }
        check_intrinsics(&self.k_a, &self.k_b)?;
        for (field, size) in [("size_a", self.size_a), ("size_b", self.size_b)] {
            if let Some([w, h]) = size.filter(|[w, h]| *w == 0 || *h == 0) {
                return Err(format!("{field} [{w}, {h}] is not a positive image size"));
            }
        }
        if let Some(o) = self.overlap.filter(|o| !(0.0..=1.0).contains(o)) {
            return Err(format!("overlap {o} is not in [0, 1]"));
        }
        if let Some(b) = self.baseline.filter(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(format!("baseline {b} is not a finite distance"));
        }
        check_angle("axis_angle_deg", self.axis_angle_deg)
    }
}

impl From<&crate::pairs::Pair> for PairRecord {
    fn from(p: &crate::pairs::Pair) -> Self {
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        Self {
            scene: Some(p.scene.clone()),
            index_a: Some(p.index_a),
            index_b: Some(p.index_b),
            id_a: Some(p.id_a.clone()),
            id_b: Some(p.id_b.clone()),
            image_a: path(&p.image_a),
            image_b: path(&p.image_b),
            size_a: Some(p.size_a),
            size_b: Some(p.size_b),
            k_a: Some(p.k_a),
            k_b: Some(p.k_b),
            q: Some(p.q),
            t: Some(p.t),
            overlap: Some(p.overlap),
            baseline: Some(p.baseline),
            axis_angle_deg: Some(p.axis_angle_deg),
        }
    }
}
