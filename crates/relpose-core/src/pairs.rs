//! View pairs of a scene whose truncated frusta overlap, with ground-truth relative poses.

use std::path::PathBuf;

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::ImageSize;
use crate::datasets::{DepthRange, Scene, View};
use crate::frustum::Frustum;
use crate::pose::{GeometryError, RelativePose};

/// Why pairs could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PairsError {
    /// A view has no depth range and none could be estimated.
    #[error(
        "view {id} has no depth range and the scene's cameras do not look at a common point; \
         give one with --near and --far"
    )]
    NoDepthRange {
        /// The view.
        id: String,
    },
    /// A depth range is empty or not positive.
    #[error("depth range near {near} far {far} is invalid: need 0 < near < far")]
    InvalidDepthRange {
        /// Near depth.
        near: f64,
        /// Far depth.
        far: f64,
    },
    /// The threshold is not in [0, 1].
    #[error("minimum overlap {0} is not in [0, 1]")]
    InvalidMinOverlap(f64),
    /// The scene has fewer than two views.
    #[error("scene '{0}' has fewer than two views")]
    TooFewViews(String),
    /// Two views share a camera centre (no translation direction).
    #[error("views {a} and {b}: {source}")]
    Degenerate {
        /// First view.
        a: String,
        /// Second view.
        b: String,
        /// Why.
        #[source]
        source: GeometryError,
    },
}

/// Options of [`generate`].
#[derive(Debug, Clone, PartialEq)]
pub struct PairOptions {
    /// Keep pairs whose overlap (intersection over the smaller frustum) is at least this.
    pub min_overlap: f64,
    /// Depth range for every view, overriding the dataset's.
    pub depth_range: Option<DepthRange>,
}

impl Default for PairOptions {
    fn default() -> Self {
        Self { min_overlap: DEFAULT_MIN_OVERLAP, depth_range: None }
    }
}

impl PairOptions {
    /// Sets the minimum overlap.
    pub fn with_min_overlap(mut self, min_overlap: f64) -> Self {
        self.min_overlap = min_overlap;
        self
    }

    /// Sets the depth range of every view.
    pub fn with_depth_range(mut self, range: DepthRange) -> Self {
        self.depth_range = Some(range);
        self
    }
}

/// The default minimum overlap (see the README for the pair counts it gives on DTU).
pub const DEFAULT_MIN_OVERLAP: f64 = 0.5;

/// A generated pair with its complete ground truth (written as one entry of the "Pair list"
/// format of docs/FORMATS.md; read back as [`crate::records::PairRecord`], whose fields are
/// optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    /// Scene name.
    pub scene: String,
    /// Index of view a.
    pub index_a: usize,
    /// Index of view b.
    pub index_b: usize,
    /// Id of view a.
    pub id_a: String,
    /// Id of view b.
    pub id_b: String,
    /// Image of view a.
    pub image_a: Option<PathBuf>,
    /// Image of view b.
    pub image_b: Option<PathBuf>,
    /// Image size of view a, [w, h].
    pub size_a: [u32; 2],
    /// Image size of view b, [w, h].
    pub size_b: [u32; 2],
    /// Intrinsics of view a, row-major.
    pub k_a: [f64; 9],
    /// Intrinsics of view b, row-major.
    pub k_b: [f64; 9],
    /// Relative rotation a -> b, (w, x, y, z), w >= 0.
    pub q: [f64; 4],
    /// Unit translation direction a -> b.
    pub t: [f64; 3],
    /// Intersection volume over the smaller frustum's volume.
    pub overlap: f64,
    /// Distance between the camera centres.
    pub baseline: f64,
    /// Angle between the optical axes, degrees.
    pub axis_angle_deg: f64,
}

impl Pair {
    /// The ground-truth relative pose.
    pub fn relative_pose(&self) -> Result<RelativePose, GeometryError> {
        RelativePose::from_raw(self.q, self.t)
    }

    /// Image size of view a.
    pub fn image_size_a(&self) -> ImageSize {
        ImageSize::new(self.size_a[0], self.size_a[1])
    }

    /// Image size of view b.
    pub fn image_size_b(&self) -> ImageSize {
        ImageSize::new(self.size_b[0], self.size_b[1])
    }
}

/// The point closest (least squares) to all optical axes of the scene, if well defined.
pub fn common_focus(views: &[View]) -> Option<Vector3<f64>> {
    let mut a = nalgebra::Matrix3::zeros();
    let mut b = Vector3::zeros();
    for v in views {
        let d = v.camera.optical_axis();
        let p = nalgebra::Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * v.camera.center();
    }
    // Parallel axes (e.g. forward motion) make this singular.
    let eig = a.symmetric_eigenvalues();
    if eig.min() < 1e-6 * eig.max().max(1e-300) {
        return None;
    }
    a.lu().solve(&b)
}

/// A depth range for every view: the override, the dataset's, or one estimated from the
/// common focus of the cameras (half to one and a half times its depth in each camera).
pub fn depth_ranges(scene: &Scene, options: &PairOptions) -> Result<Vec<DepthRange>, PairsError> {
    if let Some(r) = options.depth_range {
        if !(r.near > 0.0 && r.far > r.near && r.far.is_finite()) {
            return Err(PairsError::InvalidDepthRange { near: r.near, far: r.far });
        }
        return Ok(vec![r; scene.views.len()]);
    }
    let focus = common_focus(&scene.views);
    scene
        .views
        .iter()
        .map(|v| {
            if let Some(r) = v.depth_range {
                return Ok(r);
            }
            let z = focus.map(|f| v.camera.pose.apply(&f).z).filter(|z| *z > 0.0);
            z.map(|z| DepthRange { near: 0.5 * z, far: 1.5 * z })
                .ok_or_else(|| PairsError::NoDepthRange { id: v.id.clone() })
        })
        .collect()
}

/// All pairs `(a, b)`, `a < b`, whose frusta overlap by at least `options.min_overlap`,
/// computed in parallel, in index order.
pub fn generate(scene: &Scene, options: &PairOptions) -> Result<Vec<Pair>, PairsError> {
    if !(0.0..=1.0).contains(&options.min_overlap) {
        return Err(PairsError::InvalidMinOverlap(options.min_overlap));
    }
    let n = scene.views.len();
    if n < 2 {
        return Err(PairsError::TooFewViews(scene.name.clone()));
    }
    let ranges = depth_ranges(scene, options)?;
    let frusta: Vec<Frustum> = scene
        .views
        .par_iter()
        .zip(&ranges)
        .map(|(v, r)| Frustum::new(&v.camera, v.image_size, *r))
        .collect();
    let index_pairs: Vec<(usize, usize)> =
        (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    let records: Vec<Option<Pair>> = index_pairs
        .par_iter()
        .map(|&(a, b)| {
            let overlap = frusta[a].overlap(&frusta[b]);
            if overlap <= 0.0 || overlap < options.min_overlap {
                return Ok(None);
            }
            pair_record(scene, a, b, overlap).map(Some)
        })
        .collect::<Result<_, PairsError>>()?;
    Ok(records.into_iter().flatten().collect())
}

fn row_major(k: &nalgebra::Matrix3<f64>) -> [f64; 9] {
    let t = k.transpose();
    let mut out = [0.0; 9];
    out.copy_from_slice(t.as_slice());
    out
}

/// The record of pair `(a, b)` with a given overlap.
pub fn pair_record(scene: &Scene, a: usize, b: usize, overlap: f64) -> Result<Pair, PairsError> {
    let (va, vb) = (&scene.views[a], &scene.views[b]);
    let rel = RelativePose::between(&va.camera.pose, &vb.camera.pose)
        .map_err(|source| PairsError::Degenerate { a: va.id.clone(), b: vb.id.clone(), source })?;
    let cos = va.camera.optical_axis().dot(&vb.camera.optical_axis()).clamp(-1.0, 1.0);
    Ok(Pair {
        scene: scene.name.clone(),
        index_a: a,
        index_b: b,
        id_a: va.id.clone(),
        id_b: vb.id.clone(),
        image_a: va.image.clone(),
        image_b: vb.image.clone(),
        size_a: [va.image_size.width, va.image_size.height],
        size_b: [vb.image_size.width, vb.image_size.height],
        k_a: row_major(&va.camera.k),
        k_b: row_major(&vb.camera.k),
        q: rel.q_wxyz(),
        t: rel.t(),
        overlap,
        baseline: (va.camera.center() - vb.camera.center()).norm(),
        axis_angle_deg: cos.acos().to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::{dtu, test_util::test_data};

    #[test]
    fn every_dtu49_pair_intersects() {
        let rig = dtu::load_rig(&test_data().join("dtu_calibration/cal18"), 49).unwrap();
        let all = generate(&rig, &PairOptions::default().with_min_overlap(0.0)).unwrap();
        assert_eq!(all.len(), 1176);
        let default = generate(&rig, &PairOptions::default()).unwrap();
        assert!(default.len() < all.len() && !default.is_empty());
        assert!(default.iter().all(|p| p.overlap >= DEFAULT_MIN_OVERLAP && p.index_a < p.index_b));
        // Records agree with the relative pose of the cameras.
        let p = &all[0];
        let rel =
            RelativePose::between(&rig.views[0].camera.pose, &rig.views[1].camera.pose).unwrap();
        assert_eq!(p.q, rel.q_wxyz());
        assert!((p.baseline - 120.0).abs() < 40.0);
        assert_eq!(p.k_a[0], rig.views[0].camera.k[(0, 0)]);
        assert_eq!(p.k_a[2], rig.views[0].camera.k[(0, 2)]);
    }

    #[test]
    fn depth_range_is_estimated_for_rings() {
        let scene =
            crate::datasets::middlebury::load(&test_data().join("dino_sparse_ring/dinoSR_par.txt"))
                .unwrap();
        let ranges = depth_ranges(&scene, &PairOptions::default()).unwrap();
        assert!(ranges.iter().all(|r| r.near > 0.1 && r.far < 2.0), "{ranges:?}");
        let pairs = generate(&scene, &PairOptions::default().with_min_overlap(0.0)).unwrap();
        assert!(!pairs.is_empty());
    }

    #[test]
    fn bad_options_are_rejected() {
        let rig = dtu::load_rig(&test_data().join("dtu_calibration/cal18"), 3).unwrap();
        assert_eq!(
            generate(&rig, &PairOptions::default().with_min_overlap(1.5)),
            Err(PairsError::InvalidMinOverlap(1.5))
        );
        let bad = PairOptions::default().with_depth_range(DepthRange { near: 5.0, far: 1.0 });
        assert!(matches!(generate(&rig, &bad), Err(PairsError::InvalidDepthRange { .. })));
        let one = Scene { name: "one".into(), views: rig.views[..1].to_vec() };
        assert_eq!(
            generate(&one, &PairOptions::default()),
            Err(PairsError::TooFewViews("one".into()))
        );
    }
}
