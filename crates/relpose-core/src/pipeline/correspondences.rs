//! What a pose from matches was solved on: the matches in each image's pixels, their scores,
//! which of them the pose explains (the inlier mask) and the intrinsics the solver used. The
//! typed result of one pair ([`Estimate`]) carries them beside its record, for pictures
//! (`relpose infer --draw`, Python's `PoseEstimate.draw`) and for users who want the matches.

use nalgebra::Matrix3;

use crate::pose::RelativePose;
use crate::records::EstimateRecord;

/// The correspondences a pose from matches was solved on.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Correspondences {
    /// Per match: (x, y) in image a, then (x, y) in image b, in each input image's pixels
    /// (from the top-left, the image as decoded).
    pub points: Vec<[f64; 4]>,
    /// Per match: LighterGlue's matching probability, or the descriptors' cosine similarity
    /// for nearest-neighbour matches.
    pub scores: Vec<f32>,
    /// Per match: whether the pose explains it (within the solver's epipolar threshold).
    pub inliers: Vec<bool>,
    /// The intrinsics the pose was solved with, of image a then b (given, read or, without
    /// intrinsics, the focal length the solver settled on).
    pub k: [Matrix3<f64>; 2],
}

impl Correspondences {
    /// The number of matches.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there is no match.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The number of inliers.
    pub fn inlier_count(&self) -> usize {
        self.inliers.iter().filter(|&&i| i).count()
    }
}

/// One pair's estimate: its pose, its record (pose, source, confidence, degeneracy, the K
/// used ..., docs/FORMATS.md) and, for a pose from matches, the correspondences it was solved
/// on.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// The pose; `None` when the method found none (the record's `q` and `t` are null).
    pub pose: Option<RelativePose>,
    /// The estimate record, as written by `relpose infer`.
    pub record: EstimateRecord,
    /// The matches of a pose from matches; `None` for the CNN's pose and for failures.
    pub correspondences: Option<Correspondences>,
}

impl Estimate {
    /// The estimate of a record read back (from a file of `relpose infer`'s records, whose
    /// poses the reader checked): the record's `q` and `t` as the pose (`None` where they are
    /// null), without matches.
    pub fn from_record(record: EstimateRecord) -> Self {
        let pose = match (record.q, record.t) {
            (Some(q), Some(t)) => RelativePose::from_raw(q, t).ok(),
            _ => None,
        };
        Self { pose, record, correspondences: None }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts() {
        let c = Correspondences {
            points: vec![[0.0; 4]; 3],
            scores: vec![0.9, 0.2, 0.8],
            inliers: vec![true, false, true],
            k: [Matrix3::identity(); 2],
        };
        assert_eq!((c.len(), c.inlier_count(), c.is_empty()), (3, 2, false));
    }
}
