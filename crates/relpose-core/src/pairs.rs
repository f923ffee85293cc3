//! View pairs of a scene whose truncated frusta overlap, with ground-truth relative poses.

use std::path::PathBuf;

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::ImageSize;
use crate::camera::common_focus;
use crate::datasets::colmap::Covisibility;
use crate::datasets::{Scene, View};
use crate::frustum::{DepthRange, Frustum};
use crate::pose::{GeometryError, RelativePose};

/// Why pairs could not be generated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PairsError {
    /// A view has no depth range and none could be estimated (the caller may give one:
    /// [`PairOptions::with_depth_range`]).
    #[error("view {id} has no depth range and the scene's cameras do not look at a common point")]
    NoDepthRange {
        /// The view.
        id: String,
    },
    /// The depth range given in the options ([`PairOptions::with_depth_range`]) is not usable
    /// (see [`DepthRange::check`]).
    #[error("the depth range given for every view is invalid: {reason}")]
    InvalidGivenDepthRange {
        /// Near depth.
        near: f64,
        /// Far depth.
        far: f64,
        /// Which condition failed.
        reason: String,
    },
    /// A view's depth range (the dataset's, or one estimated from the cameras' common focus) is
    /// not usable (see [`DepthRange::check`]).
    #[error("the depth range of {what} is invalid: {reason}")]
    InvalidDepthRange {
        /// Whose range: the view, and where its range came from.
        what: String,
        /// Near depth.
        near: f64,
        /// Far depth.
        far: f64,
        /// Which condition failed.
        reason: String,
    },
    /// A view's frustum has no finite, positive volume (a degenerate camera or image size).
    #[error(
        "view {id}: its frustum has volume {volume:?} (need a finite positive volume; check the \
         camera's focal length, the image size {size} and the depth range)"
    )]
    DegenerateFrustum {
        /// The view.
        id: String,
        /// The volume computed.
        volume: f64,
        /// The view's image size.
        size: ImageSize,
    },
    /// The overlap of two frusta could not be computed as a finite number.
    #[error("views {a} and {b}: frustum overlap is {overlap}, not a number in [0, 1]")]
    NonFiniteOverlap {
        /// First view.
        a: String,
        /// Second view.
        b: String,
        /// The value computed.
        overlap: f64,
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

/// The default minimum overlap (docs/GUIDE.md lists the pair counts it gives on DTU).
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

/// A depth range for every view: the override, the dataset's, or one estimated from the
/// common focus of the cameras (half to one and a half times its depth in each camera). Every
/// range is checked with [`DepthRange::check`].
pub fn depth_ranges(scene: &Scene, options: &PairOptions) -> Result<Vec<DepthRange>, PairsError> {
    let checked = |r: DepthRange, what: &dyn Fn() -> String| {
        r.check().map(|()| r).map_err(|reason| PairsError::InvalidDepthRange {
            what: what(),
            near: r.near,
            far: r.far,
            reason,
        })
    };
    if let Some(r) = options.depth_range {
        r.check().map_err(|reason| PairsError::InvalidGivenDepthRange {
            near: r.near,
            far: r.far,
            reason,
        })?;
        return Ok(vec![r; scene.views.len()]);
    }
    let focus = common_focus(scene.views.iter().map(|v| &v.camera));
    scene
        .views
        .iter()
        .map(|v| {
            let what = || format!("view {}", v.id);
            if let Some(r) = v.depth_range {
                return checked(r, &what);
            }
            let z = focus.map(|f| v.camera.pose.apply(&f).z).filter(|z| *z > 0.0);
            let r = z
                .map(|z| DepthRange { near: 0.5 * z, far: 1.5 * z })
                .ok_or_else(|| PairsError::NoDepthRange { id: v.id.clone() })?;
            checked(r, &|| format!("view {} (from the cameras' common focus)", v.id))
        })
        .collect()
}

/// The pairs [`generate`] found, and those it had to leave out.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSet {
    /// The pairs, in index order.
    pub pairs: Vec<Pair>,
    /// Pairs `(index_a, index_b)` that overlap enough but whose cameras share their centre
    /// (no baseline, so no translation direction): left out of `pairs`.
    pub no_baseline: Vec<(usize, usize)>,
}

impl PairSet {
    /// One sentence on the pairs left out for lack of a baseline (naming the first few by
    /// their view ids), or `None` when there are none.
    pub fn no_baseline_note(&self, scene: &Scene) -> Option<String> {
        if self.no_baseline.is_empty() {
            return None;
        }
        const SHOWN: usize = 5;
        let names: Vec<String> = self
            .no_baseline
            .iter()
            .take(SHOWN)
            .map(|&(a, b)| format!("{}-{}", scene.views[a].id, scene.views[b].id))
            .collect();
        let more = self.no_baseline.len().saturating_sub(SHOWN);
        Some(format!(
            "{}: left out {} pair{} whose views share their camera centre (no baseline, so no \
             translation direction): {}{}",
            scene.name,
            self.no_baseline.len(),
            if self.no_baseline.len() == 1 { "" } else { "s" },
            names.join(", "),
            if more > 0 { format!(" and {more} more") } else { String::new() }
        ))
    }
}

/// Frusta whose volume is below this fraction of their extent cubed are flat: an image of
/// no width or height, or a camera whose corners overflowed (real ones are about 0.01 to 1).
pub const MIN_RELATIVE_VOLUME: f64 = 1e-12;

/// Baselines below this fraction of the scene's extent count as none: the translation
/// direction of two (nearly) coincident centres is rounding noise.
pub const MIN_RELATIVE_BASELINE: f64 = 1e-9;

/// The largest distance of a camera centre from their mean (at least the smallest positive
/// number, so that a relative threshold stays meaningful).
fn scene_extent(views: &[View]) -> f64 {
    let n = views.len().max(1) as f64;
    let mean = views.iter().map(|v| v.camera.center()).sum::<Vector3<f64>>() / n;
    views.iter().map(|v| (v.camera.center() - mean).norm()).fold(f64::MIN_POSITIVE, f64::max)
}

/// All pairs `(a, b)`, `a < b`, whose frusta overlap by at least `options.min_overlap`,
/// computed in parallel, in index order. Pairs of views that share a camera centre have no
/// translation direction: they are left out and listed in [`PairSet::no_baseline`].
///
/// Errors on invalid options or depth ranges, and on a frustum or overlap that is not finite
/// (a degenerate camera), so that no pair is silently kept or dropped for a NaN.
pub fn generate(scene: &Scene, options: &PairOptions) -> Result<PairSet, PairsError> {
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
        .map(|(v, r)| {
            let f = Frustum::new(&v.camera, v.image_size, *r);
            let volume = f.volume();
            if volume.is_finite() && f.relative_volume() > MIN_RELATIVE_VOLUME {
                Ok(f)
            } else {
                Err(PairsError::DegenerateFrustum { id: v.id.clone(), volume, size: v.image_size })
            }
        })
        .collect::<Result<_, _>>()?;
    let min_baseline = MIN_RELATIVE_BASELINE * scene_extent(&scene.views);
    let index_pairs: Vec<(usize, usize)> =
        (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    let outcomes: Vec<Option<Result<Pair, (usize, usize)>>> = index_pairs
        .par_iter()
        .map(|&(a, b)| {
            let overlap = frusta[a].overlap(&frusta[b]);
            if !(0.0..=1.0).contains(&overlap) {
                return Err(PairsError::NonFiniteOverlap {
                    a: scene.views[a].id.clone(),
                    b: scene.views[b].id.clone(),
                    overlap,
                });
            }
            if overlap <= 0.0 || overlap < options.min_overlap {
                return Ok(None);
            }
            let (ca, cb) = (scene.views[a].camera.center(), scene.views[b].camera.center());
            if (ca - cb).norm() <= min_baseline {
                return Ok(Some(Err((a, b))));
            }
            match pair_record(scene, a, b, overlap) {
                Ok(p) => Ok(Some(Ok(p))),
                Err(PairsError::Degenerate { .. }) => Ok(Some(Err((a, b)))),
                Err(e) => Err(e),
            }
        })
        .collect::<Result<_, PairsError>>()?;
    let mut set = PairSet { pairs: Vec::new(), no_baseline: Vec::new() };
    for outcome in outcomes.into_iter().flatten() {
        match outcome {
            Ok(p) => set.pairs.push(p),
            Err(ab) => set.no_baseline.push(ab),
        }
    }
    Ok(set)
}

/// A 3x3 matrix row-major, as pair lists hold intrinsics.
pub(crate) fn row_major(k: &nalgebra::Matrix3<f64>) -> [f64; 9] {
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

/// The pairs of `scene` whose co-visibility overlap ([`Covisibility::overlap`], counts for
/// this scene) is at least `min_overlap` (and above 0), in index order, with the overlap in the record's
/// `overlap` field. As [`generate`], pairs of views that share a camera centre
/// are left out and listed in [`PairSet::no_baseline`].
pub fn covisible(
    scene: &Scene,
    covisibility: &Covisibility,
    min_overlap: f64,
) -> Result<PairSet, PairsError> {
    if !(0.0..=1.0).contains(&min_overlap) {
        return Err(PairsError::InvalidMinOverlap(min_overlap));
    }
    if scene.views.len() < 2 {
        return Err(PairsError::TooFewViews(scene.name.clone()));
    }
    let mut set = PairSet { pairs: Vec::new(), no_baseline: Vec::new() };
    for &(a, b) in covisibility.shared.keys() {
        let overlap = covisibility.overlap(a, b);
        if overlap <= 0.0 || overlap < min_overlap {
            continue;
        }
        match pair_record(scene, a, b, overlap) {
            Ok(p) => set.pairs.push(p),
            Err(PairsError::Degenerate { .. }) => set.no_baseline.push((a, b)),
            Err(e) => return Err(e),
        }
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::{dtu, test_util::test_data};

    #[test]
    fn every_dtu49_pair_intersects() {
        let rig = dtu::load_rig(&test_data().join("dtu_calibration/cal18"), 49).unwrap();
        let all = generate(&rig, &PairOptions::default().with_min_overlap(0.0)).unwrap().pairs;
        assert_eq!(all.len(), 1176);
        let default = generate(&rig, &PairOptions::default()).unwrap().pairs;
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
        assert!(!pairs.pairs.is_empty());
    }

    #[test]
    fn bad_options_are_rejected() {
        let rig = dtu::load_rig(&test_data().join("dtu_calibration/cal18"), 3).unwrap();
        assert_eq!(
            generate(&rig, &PairOptions::default().with_min_overlap(1.5)),
            Err(PairsError::InvalidMinOverlap(1.5))
        );
        let bad = PairOptions::default().with_depth_range(DepthRange { near: 5.0, far: 1.0 });
        assert!(matches!(generate(&rig, &bad), Err(PairsError::InvalidGivenDepthRange { .. })));
        let one = Scene { name: "one".into(), views: rig.views[..1].to_vec() };
        assert_eq!(
            generate(&one, &PairOptions::default()),
            Err(PairsError::TooFewViews("one".into()))
        );
    }

    #[test]
    fn depth_ranges_that_overflow_the_frusta_are_rejected() {
        // far 1e150 made every overlap NaN (and NaN passed the threshold); 1e308 and inf made
        // every frustum degenerate, silently dropping all pairs.
        let rig = dtu::bundled_rig(49).unwrap();
        for (near, far) in [
            (1.0, 1e150),
            (1.0, 1e308),
            (1.0, f64::INFINITY),
            (f64::NAN, 10.0),
            (0.0, 10.0),
            (1e-300, 1.0),
            (1e-3, 1e7),
        ] {
            let options = PairOptions::default()
                .with_min_overlap(0.0)
                .with_depth_range(DepthRange { near, far });
            let err = generate(&rig, &options).unwrap_err();
            assert!(
                matches!(err, PairsError::InvalidGivenDepthRange { .. }),
                "{near} {far}: {err}"
            );
            // The core says what was wrong; the CLI names its flags (`relpose pairs`).
            let msg = err.to_string();
            assert!(msg.contains("given for every view") && !msg.contains("--"), "{msg}");
        }
        // The largest accepted range still gives finite overlaps for all pairs.
        let options = PairOptions::default()
            .with_min_overlap(0.0)
            .with_depth_range(DepthRange { near: 1.0, far: 1.0 * DepthRange::MAX_DEPTH_RATIO });
        let set = generate(&rig, &options).unwrap();
        assert_eq!(set.pairs.len(), 1176);
        assert!(set.pairs.iter().all(|p| p.overlap.is_finite() && p.overlap > 0.0));
        // A dataset's own range is checked too, naming the view.
        let mut scene = rig.clone();
        scene.views[4].depth_range = Some(DepthRange { near: 425.0, far: 1e300 });
        let err = generate(&scene, &PairOptions::default()).unwrap_err().to_string();
        assert!(err.contains("view 005"), "{err}");
    }

    #[test]
    fn degenerate_cameras_are_errors_not_silent_drops() {
        let mut scene = dtu::bundled_rig(5).unwrap();
        // A focal length so small that the frustum's corners overflow.
        scene.views[2].camera.k[(0, 0)] = 1e-300;
        let err = generate(&scene, &PairOptions::default()).unwrap_err();
        assert!(
            matches!(err, PairsError::DegenerateFrustum { ref id, .. } if id == "003"),
            "{err}"
        );
        let mut scene = dtu::bundled_rig(5).unwrap();
        scene.views[1].image_size = ImageSize::new(0, 1200);
        let err = generate(&scene, &PairOptions::default()).unwrap_err();
        assert!(
            matches!(err, PairsError::DegenerateFrustum { ref id, .. } if id == "002"),
            "{err}"
        );
    }

    #[test]
    fn pairs_without_baseline_are_left_out_and_counted() {
        // Views 1 and 3 share their centre (view 3 is view 1 rolled by 180 degrees), as
        // dino0002 and dino0049 of Middlebury's dino do.
        let mut scene = dtu::bundled_rig(4).unwrap();
        let roll = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI);
        let c = scene.views[1].camera.center();
        let rotation = roll * scene.views[1].camera.pose.rotation;
        scene.views[3].camera.pose = crate::pose::Pose::from_center(rotation, &c);
        let set = generate(&scene, &PairOptions::default().with_min_overlap(0.0)).unwrap();
        assert_eq!(set.no_baseline, vec![(1, 3)]);
        assert_eq!(set.pairs.len(), 5);
        assert!(!set.pairs.iter().any(|p| (p.index_a, p.index_b) == (1, 3)));
        let note = set.no_baseline_note(&scene).unwrap();
        assert!(note.contains("left out 1 pair ") && note.contains("002-004"), "{note}");
        assert_eq!(
            generate(&dtu::bundled_rig(4).unwrap(), &PairOptions::default())
                .unwrap()
                .no_baseline_note(&scene),
            None
        );
    }

    #[test]
    fn real_dino_with_shared_centres_gives_pairs() {
        let Some(par) = crate::datasets::test_util::shared_data("middlebury_dino/dino_par.txt")
        else {
            return;
        };
        let scene = crate::datasets::middlebury::load(&par).unwrap();
        let set = generate(&scene, &PairOptions::default()).unwrap();
        assert!(set.pairs.len() > 1000, "{}", set.pairs.len());
        let ids: Vec<(String, String)> = set
            .no_baseline
            .iter()
            .map(|&(a, b)| (scene.views[a].id.clone(), scene.views[b].id.clone()))
            .collect();
        assert!(ids.contains(&("dino0002".into(), "dino0049".into())), "{ids:?}");
    }
}
