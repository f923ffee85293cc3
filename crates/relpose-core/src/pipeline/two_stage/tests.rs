//! Tests of the one-pair solve of `features` and `two-stage` on synthetic views: the focal
//! length chosen without intrinsics, the inlier threshold at the working resolution and
//! LighterGlue's score in the decision.

use super::*;

/// Features of two 640x480 views of random points (f = 800, principal points at the
/// centres, the same unit descriptor for both projections of a point, so that mutual
/// nearest neighbours find every correspondence) for the pose (r, c2) of camera 2.
fn two_views(r: nalgebra::Rotation3<f64>, c2: Vector3<f64>) -> (Features, Features) {
    let mut rng = crate::rng::Rng::new(7, 1);
    let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
    let size = ImageSize::new(640, 480);
    let empty = || Features {
        keypoints: Vec::new(),
        scores: Vec::new(),
        descriptors: Vec::new(),
        image_size: size,
    };
    let (mut fa, mut fb) = (empty(), empty());
    let inside = |p: Vector3<f64>| {
        let q = k * p;
        let (x, y) = (q.x / q.z, q.y / q.z);
        (p.z > 0.5 && (0.0..640.0).contains(&x) && (0.0..480.0).contains(&y))
            .then_some([x as f32, y as f32])
    };
    while fa.len() < 300 {
        let p = Vector3::new(rng.range(-2.0, 2.0), rng.range(-1.5, 1.5), rng.range(4.0, 7.0));
        let (Some(u1), Some(u2)) = (inside(p), inside(r * (p - c2))) else { continue };
        let mut d: Vec<f32> = (0..crate::features::DIM).map(|_| rng.normal() as f32).collect();
        crate::features::extract::l2_normalise(&mut d);
        for (f, u) in [(&mut fa, u1), (&mut fb, u2)] {
            f.keypoints.push(u);
            f.scores.push(1.0);
            f.descriptors.extend_from_slice(&d);
        }
    }
    (fa, fb)
}

fn errors(a: &RelativePose, b: &RelativePose) -> (f64, f64) {
    use crate::metrics::{rotation_error_deg, translation_angle_error_deg};
    let roe = rotation_error_deg(a.q_wxyz(), b.q_wxyz()).unwrap();
    (roe, translation_angle_error_deg(a.t(), b.t()).unwrap())
}

fn mnn() -> TwoStageOptions {
    TwoStageOptions { matcher: Matcher::Mnn, ..TwoStageOptions::default() }
}

#[test]
fn without_intrinsics_a_general_pair_gets_its_focal_length_from_the_matches() {
    let r = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 0.35);
    let (fa, fb) = two_views(r, Vector3::new(0.8, 1.2, 0.3));
    let e = estimate_pair(&fa, &fb, None, None, &mnn(), None).unwrap();
    assert_eq!((e.source, e.intrinsics), (EstimateSource::Matches, IntrinsicsSource::SharedFocal));
    let pose = e.pose.unwrap();
    let truth = RelativePose::new(
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
        &-(r * Vector3::new(0.8, 1.2, 0.3)),
    )
    .unwrap();
    let (roe, rte) = errors(&pose, &truth);
    assert!(roe < 0.5 && rte < 1.0, "ROE {roe} RTE {rte}");
}

/// An orbit by `angle` radians about a point 5.5 ahead: the optical axes meet there, so
/// the matches do not determine the focal length.
fn fixating(angle: f64) -> (Features, Features, RelativePose) {
    let r = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), angle);
    let target = Vector3::new(0.0, 0.0, 5.5);
    let c2 = target - r.inverse() * target;
    let (fa, fb) = two_views(r, c2);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    (fa, fb, RelativePose::new(q, &-(r * c2)).unwrap())
}

#[test]
fn without_intrinsics_a_fixating_pair_prefers_the_assumed_focal_length() {
    let (fa, fb, truth) = fixating(0.3);
    let e = estimate_pair(&fa, &fb, None, None, &mnn(), None).unwrap();
    assert_eq!(e.source, EstimateSource::Matches);
    assert!(
        matches!(e.intrinsics, IntrinsicsSource::PriorFocal | IntrinsicsSource::SharedFocal),
        "{:?}",
        e.intrinsics
    );
    // f = 800 assumed 640: the angles shrink a little, the direction holds
    let (roe, rte) = errors(&e.pose.unwrap(), &truth);
    assert!(roe < 8.0 && rte < 15.0, "ROE {roe} RTE {rte}");
    // with K known, the calibrated solver is exact
    let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
    let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
    let e = estimate_pair(&fa, &fb, Some(&known), None, &mnn(), None).unwrap();
    let (roe, rte) = errors(&e.pose.unwrap(), &truth);
    assert!(roe < 0.2 && rte < 0.5, "ROE {roe} RTE {rte}");
}

#[test]
fn without_intrinsics_the_cnn_rotation_picks_among_the_supported_focal_lengths() {
    let (fa, fb, truth) = fixating(0.3);
    let turned = |deg: f64| {
        let off = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), deg.to_radians());
        RelativePose::new(off * truth.rotation, &truth.direction).unwrap()
    };
    // a CNN pose 3 degrees off chooses a pose near the truth (f = 1.25 x the long side;
    // the hypotheses 1.0 and 1.414 are the nearest)
    let e = estimate_pair(&fa, &fb, None, Some(&turned(3.0)), &mnn(), None).unwrap();
    assert_eq!((e.source, e.intrinsics), (EstimateSource::Matches, IntrinsicsSource::CnnFocal));
    let (roe, rte) = errors(&e.pose.unwrap(), &truth);
    assert!(roe < 4.0 && rte < 10.0, "ROE {roe} RTE {rte}");
    // a CNN 40 degrees off agrees with no supported pose: it has no say, the estimate is
    // the one without a CNN
    let alone = estimate_pair(&fa, &fb, None, None, &mnn(), None).unwrap();
    let e = estimate_pair(&fa, &fb, None, Some(&turned(40.0)), &mnn(), None).unwrap();
    assert_ne!(e.intrinsics, IntrinsicsSource::CnnFocal);
    assert_eq!((e.pose, e.intrinsics), (alone.pose, alone.intrinsics));
}

#[test]
fn the_inlier_threshold_grows_with_the_working_resolution() {
    // the views at 8 times the size (5120x3840), keypoints off by up to 4 pixels there:
    // half a pixel where features are detected at 640
    let (mut fa, mut fb) = two_views(
        nalgebra::Rotation3::from_euler_angles(0.0, 0.1, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
    );
    let mut rng = crate::rng::Rng::new(11, 1);
    for f in [&mut fa, &mut fb] {
        f.image_size = ImageSize::new(5120, 3840);
        for p in &mut f.keypoints {
            for v in p.iter_mut() {
                *v = *v * 8.0 + rng.range(-4.0, 4.0) as f32;
            }
        }
    }
    let m: Vec<_> =
        (0..fa.len()).map(|i| crate::features::Match { a: i, b: i, similarity: 0.9 }).collect();
    let k = Matrix3::new(6400.0, 0.0, 2559.5, 0.0, 6400.0, 1919.5, 0.0, 0.0, 1.0);
    let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
    let capped = TwoStageOptions { max_side: Some(640), ..TwoStageOptions::default() };
    assert!((capped.working_scale(fa.image_size, fb.image_size) - 8.0).abs() < 1e-12);
    let full = TwoStageOptions { max_side: None, ..capped };
    assert_eq!(full.working_scale(fa.image_size, fb.image_size), 1.0);
    // (an image below the cap is not scaled)
    assert_eq!(capped.working_scale(ImageSize::new(640, 480), ImageSize::new(320, 240)), 1.0);
    let inliers = |o: &TwoStageOptions| solve(&fa, &fb, &m, true, Some(&known), None, None, o);
    let (at_cap, at_full) =
        (inliers(&capped).unwrap().inliers, inliers(&full).map_or(0, |s| s.inliers));
    assert!(at_cap >= 290 && at_full < 200, "{at_cap} {at_full} of {}", m.len());
    let tiny = TwoStageOptions { max_side: Some(16), ..capped };
    assert!(tiny.check().unwrap_err().to_string().contains("max_side"));
}

#[test]
fn lighterglue_poses_are_weak_when_their_inliers_score_low() {
    assert!((inlier_mean(&[0.2, 0.9, 0.5], &[true, false, true]) - 0.35).abs() < 1e-12);
    assert_eq!(inlier_mean(&[0.7], &[false]), 0.0);
    let (fa, fb) = two_views(nalgebra::Rotation3::identity(), Vector3::new(1.0, 0.0, 0.0));
    let m: Vec<_> =
        (0..fa.len()).map(|i| crate::features::Match { a: i, b: i, similarity: 0.3 }).collect();
    let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
    let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
    let opts = TwoStageOptions::default();
    let as_glue = solve(&fa, &fb, &m, true, Some(&known), None, None, &opts).unwrap();
    assert_eq!(as_glue.inliers, fa.len());
    assert!((as_glue.score.unwrap() - 0.3).abs() < 1e-6);
    // 300 inliers at probability 0.3: weak; as cosine scores (mnn): not
    assert!(!as_glue.scored_well(&opts));
    let as_mnn = solve(&fa, &fb, &m, false, Some(&known), None, None, &opts).unwrap();
    assert!(as_mnn.score.is_none() && as_mnn.scored_well(&opts));
    let off = TwoStageOptions { min_match_score: 0.0, ..opts };
    assert!(as_glue.scored_well(&off));
    let bad = TwoStageOptions { min_match_score: 1.5, ..opts };
    assert!(bad.check().unwrap_err().to_string().contains("min_match_score"));
}

#[test]
fn the_cnn_wins_only_where_the_model_gives_it_the_better_odds() {
    let r = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 0.2);
    let c2 = Vector3::new(1.0, 0.2, 0.1);
    let (fa, fb) = two_views(r, c2);
    let truth =
        RelativePose::new(nalgebra::UnitQuaternion::from_rotation_matrix(&r), &-(r * c2)).unwrap();
    let k = Matrix3::new(800.0, 0.0, 319.5, 0.0, 800.0, 239.5, 0.0, 0.0, 1.0);
    let known = PairIntrinsics { k_a: k, k_b: k, source: IntrinsicsSource::Given };
    let off = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.7);
    let cnn = RelativePose::new(off * truth.rotation, &truth.direction).unwrap();
    // 300 exact matches beat a CNN 40 degrees off: the matches' pose, at its odds
    let e = estimate_pair(&fa, &fb, Some(&known), Some(&cnn), &mnn(), None).unwrap();
    assert_eq!(e.source, EstimateSource::Matches);
    assert!(e.confidence > cnn_confidence(false), "{}", e.confidence);
    let (roe, rte) = errors(&e.pose.unwrap(), &truth);
    assert!(roe < 0.2 && rte < 0.5, "ROE {roe} RTE {rte}");
    // asked for more inliers than any candidate has: no pose from matches competes, so the
    // CNN's (two-stage) or none (features)
    let strict = TwoStageOptions { required_inliers: 301, ..mnn() };
    let e = estimate_pair(&fa, &fb, Some(&known), Some(&cnn), &strict, None).unwrap();
    assert_eq!((e.source, e.pose), (EstimateSource::Cnn, Some(cnn)));
    assert_eq!(e.confidence, cnn_confidence(false));
    let e = estimate_pair(&fa, &fb, Some(&known), None, &strict, None).unwrap();
    assert!(e.pose.is_none());
}
