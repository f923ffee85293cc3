use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

use super::*;
use crate::geometry::testdata::{Scene, random_rotation, random_scene};

fn errors_deg(est: &RelativePose, scene: &Scene) -> (f64, f64) {
    let r = est.rotation_matrix();
    let roe =
        (((r * scene.r.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    let rte = est.direction.dot(&scene.t.normalize()).clamp(-1.0, 1.0).acos().to_degrees();
    (roe, rte)
}

fn fast() -> RansacOptions {
    RansacOptions { min_iterations: 50, ..RansacOptions::default() }
}

#[test]
fn accurate_under_noise_and_outliers() {
    for (k, outliers) in [0.0, 0.3, 0.6, 0.8].into_iter().enumerate() {
        let mut roes = Vec::new();
        for seed in 0..6u64 {
            let scene =
                random_scene(100 + seed + 10 * k as u64, 400, (seed % 3) as u8, 0.5, outliers);
            let est = estimate_relative_pose(
                &scene.px1,
                &scene.px2,
                &scene.k1,
                &scene.k2,
                None,
                None,
                &fast(),
            )
            .unwrap();
            let (roe, rte) = errors_deg(&est.pose, &scene);
            roes.push(roe);
            // 80 true matches at 80 % outliers leave a forward motion's direction loose.
            let max_rte = if outliers > 0.7 { 8.0 } else { 5.0 };
            assert!(roe < 1.0 && rte < max_rte, "outliers {outliers} seed {seed}: {roe} {rte}");
            // Inliers found are mostly true inliers.
            let wrong = est.inliers.iter().zip(&scene.inlier).filter(|(a, b)| **a && !**b).count();
            // (Random outliers near a forward motion's epipole lie within 1 px of their line.)
            let share = if outliers > 0.7 { 0.15 } else { 0.1 };
            assert!(
                wrong as f64 <= share * est.stats.num_inliers as f64,
                "{wrong} of {}",
                est.stats.num_inliers
            );
            assert_eq!(est.source, PoseSource::Ransac);
            assert!(est.stats.refinements >= 1 && est.stats.iterations >= 50);
            assert!(est.stats.refine.final_cost <= est.stats.refine.initial_cost);
        }
    }
}

#[test]
fn the_seed_makes_it_deterministic() {
    let scene = random_scene(7, 300, 2, 0.5, 0.5);
    let run = |seed| {
        let opts = RansacOptions { seed, ..fast() };
        estimate_relative_pose(&scene.px1, &scene.px2, &scene.k1, &scene.k2, None, None, &opts)
            .unwrap()
    };
    let (a, b) = (run(3), run(3));
    assert_eq!(a.pose, b.pose);
    assert_eq!(a.inliers, b.inliers);
    assert_eq!(a.stats.iterations, b.stats.iterations);
}

#[test]
fn prosac_ordering_finds_the_model_with_few_samples() {
    let scene = random_scene(21, 1000, 2, 0.5, 0.8);
    // A matcher's score that ranks true matches first (as good ones mostly do).
    let scores: Vec<f64> = scene
        .inlier
        .iter()
        .enumerate()
        .map(|(i, &b)| if b { 1.0 } else { 0.0 } + (i % 7) as f64 * 1e-3)
        .collect();
    // 300 samples: uniform sampling draws an all-inlier sample with probability 9 %.
    let opts = RansacOptions { min_iterations: 1, max_iterations: 300, ..RansacOptions::default() };
    let with = estimate_relative_pose(
        &scene.px1,
        &scene.px2,
        &scene.k1,
        &scene.k2,
        Some(&scores),
        None,
        &opts,
    )
    .unwrap();
    assert!(errors_deg(&with.pose, &scene).0 < 1.0);
    let true_inliers = scene.inlier.iter().filter(|&&b| b).count();
    assert!(
        with.stats.num_inliers * 10 >= true_inliers * 9,
        "{} of {true_inliers}",
        with.stats.num_inliers
    );
    let without =
        estimate_relative_pose(&scene.px1, &scene.px2, &scene.k1, &scene.k2, None, None, &opts);
    if let Ok(w) = without {
        assert!(with.stats.num_inliers >= w.stats.num_inliers);
    }
    assert!(matches!(
        estimate_relative_pose(
            &scene.px1,
            &scene.px2,
            &scene.k1,
            &scene.k2,
            Some(&scores[..3]),
            None,
            &opts
        ),
        Err(SolveError::LengthMismatch { .. })
    ));
}

fn prior_of(scene: &Scene, angle: f64, sigma: f64) -> PosePrior {
    let mut rng = crate::rng::Rng::new(1, 1);
    let r = random_rotation(&mut rng, angle.to_radians()).into_inner() * scene.r;
    let t = random_rotation(&mut rng, angle.to_radians()) * scene.t;
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    PosePrior::new(RelativePose::new(q, &t).unwrap(), sigma)
}

#[test]
fn a_prior_filters_and_takes_over_when_matches_are_few() {
    let scene = random_scene(31, 300, 2, 0.5, 0.7);
    let prior = prior_of(&scene, 3.0, 3.0);
    let est = estimate_relative_pose(
        &scene.px1,
        &scene.px2,
        &scene.k1,
        &scene.k2,
        None,
        Some(&prior),
        &fast(),
    )
    .unwrap();
    assert!(est.stats.num_after_prior_filter < 300);
    assert_eq!(est.source, PoseSource::Ransac);
    assert!(errors_deg(&est.pose, &scene).0 < 1.0);
    // Three true matches: too few for RANSAC, the prior is refined on them.
    let idx: Vec<usize> = (0..300).filter(|&i| scene.inlier[i]).take(3).collect();
    let (a, b): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) =
        idx.iter().map(|&i| (scene.px1[i], scene.px2[i])).unzip();
    let few =
        estimate_relative_pose(&a, &b, &scene.k1, &scene.k2, None, Some(&prior), &fast()).unwrap();
    assert_eq!(few.source, PoseSource::PriorRefined);
    assert!(few.stats.refine.final_cost <= few.stats.refine.initial_cost);
    let (roe_prior, _) = errors_deg(&prior.pose, &scene);
    let (roe_few, _) = errors_deg(&few.pose, &scene);
    assert!(roe_few < roe_prior + 0.5, "{roe_few} vs prior {roe_prior}");
    // Without a prior the same input is an error, in one sentence.
    let err =
        estimate_relative_pose(&a, &b, &scene.k1, &scene.k2, None, None, &fast()).unwrap_err();
    assert_eq!(err.to_string(), "3 correspondences given, at least 5 are needed");
}

/// Matches of points 2-10 units away seen from two cameras related by `r` and a
/// translation `t`, with `noise` pixels of Gaussian noise in each image.
fn rotating_camera(
    seed: u64,
    r: &Matrix3<f64>,
    t: Vector3<f64>,
    noise: f64,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Matrix3<f64>) {
    let mut rng = crate::rng::Rng::new(seed, 4);
    let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
    let mut x1 = Vec::new();
    let mut x2 = Vec::new();
    while x1.len() < 300 {
        let p =
            Vector3::new(rng.range(-0.5, 0.5), rng.range(-0.4, 0.4), 1.0) * rng.range(2.0, 10.0);
        let q = r * p + t;
        if q.z < 0.1 {
            continue;
        }
        let u1 = k * p;
        let u2 = k * q;
        let mut jitter = || noise * rng.normal();
        x1.push(Vector2::new(u1.x / u1.z + jitter(), u1.y / u1.z + jitter()));
        x2.push(Vector2::new(u2.x / u2.z + jitter(), u2.y / u2.z + jitter()));
    }
    (x1, x2, k)
}

#[test]
fn a_pure_rotation_is_reported() {
    let mut rng = crate::rng::Rng::new(4, 4);
    let r = random_rotation(&mut rng, 0.2).into_inner();
    // keypoint noise of 0.3 to 1 px (an inlier threshold of 1 px): still a rotation alone
    for noise in [0.3, 0.6, 1.0] {
        let (x1, x2, k) = rotating_camera(4, &r, Vector3::new(1e-5, 0.0, 0.0), noise);
        let est = estimate_relative_pose(&x1, &x2, &k, &k, None, None, &fast()).unwrap();
        assert_eq!(est.degeneracy, Degeneracy::PureRotation, "{noise}: {:?}", est.stats);
        let roe = (((est.pose.rotation_matrix() * r.transpose()).trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        assert!(roe < 0.5, "{noise}: {roe}");
    }
    // a baseline of 5 % of the nearest depth (parallax of 4-20 px) determines the translation
    let (x1, x2, k) = rotating_camera(5, &r, Vector3::new(0.1, 0.0, 0.0), 1.0);
    let est = estimate_relative_pose(&x1, &x2, &k, &k, None, None, &fast()).unwrap();
    assert_ne!(est.degeneracy, Degeneracy::PureRotation, "{:?}", est.stats);
    // A general scene is not flagged.
    let scene = random_scene(5, 300, 2, 0.5, 0.2);
    let est =
        estimate_relative_pose(&scene.px1, &scene.px2, &scene.k1, &scene.k2, None, None, &fast())
            .unwrap();
    assert_eq!(est.degeneracy, Degeneracy::None, "{:?}", est.stats);
}

#[test]
fn degenerate_input_is_a_typed_error() {
    let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
    let p = vec![Vector2::new(1.0, 2.0); 10];
    let q: Vec<Vector2<f64>> = (0..10).map(|i| Vector2::new(i as f64, (i * i) as f64)).collect();
    let o = RansacOptions::default();
    assert!(matches!(
        estimate_relative_pose(&p, &q, &k, &k, None, None, &o),
        Err(SolveError::IdenticalPoints { image: 1, .. })
    ));
    let mut nan = q.clone();
    nan[4].x = f64::NAN;
    let e = estimate_relative_pose(&q, &nan, &k, &k, None, None, &o).unwrap_err();
    assert!(e.to_string().starts_with("point 2 4 is not finite"), "{e}");
    let singular = Matrix3::new(0.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
    assert!(matches!(
        estimate_relative_pose(&q, &q, &singular, &k, None, None, &o),
        Err(SolveError::InvalidIntrinsics { which: "K1", .. })
    ));
    assert!(matches!(
        estimate_relative_pose(&q[..4], &q[..4], &k, &k, None, None, &o),
        Err(SolveError::TooFewCorrespondences { got: 4, need: 5 })
    ));
    assert!(matches!(
        estimate_relative_pose(&q, &q[..9], &k, &k, None, None, &o),
        Err(SolveError::LengthMismatch { .. })
    ));
    let bad = RansacOptions { max_epipolar_error: -1.0, ..o };
    assert!(matches!(
        estimate_relative_pose(&q, &q, &k, &k, None, None, &bad),
        Err(SolveError::InvalidOption { .. })
    ));
    // Random points with no geometry: an answer or a NoModel error, never a panic.
    let mut rng = crate::rng::Rng::new(2, 2);
    let r1: Vec<Vector2<f64>> =
        (0..50).map(|_| Vector2::new(rng.range(0.0, 640.0), rng.range(0.0, 480.0))).collect();
    let r2: Vec<Vector2<f64>> =
        (0..50).map(|_| Vector2::new(rng.range(0.0, 640.0), rng.range(0.0, 480.0))).collect();
    let _ = estimate_relative_pose(&r1, &r2, &k, &k, None, None, &fast());
    let _ = estimate_shared_focal_relative_pose(
        &r1,
        &r2,
        &Vector2::new(320.0, 240.0),
        &Vector2::new(320.0, 240.0),
        None,
        &fast(),
    );
}

#[test]
fn shared_focal_pose_is_metric() {
    for seed in 0..4u64 {
        // Noise-free geometry, 30 % outliers; one camera for both views, square pixels, and
        // fresh 0.5 px noise.
        let clean = random_scene(200 + seed, 400, 3, 0.0, 0.3);
        let mut k = clean.k1;
        k[(1, 1)] = k[(0, 0)];
        let px = |y: &Vector3<f64>, i: usize, view: u8| {
            let p = k * y;
            let mut rng = crate::rng::Rng::new(seed, (i as u64) * 2 + view as u64);
            Vector2::new(p.x / p.z + 0.5 * rng.normal(), p.y / p.z + 0.5 * rng.normal())
        };
        let x1: Vec<Vector2<f64>> = clean.y1.iter().enumerate().map(|(i, y)| px(y, i, 1)).collect();
        let x2: Vec<Vector2<f64>> = clean.y2.iter().enumerate().map(|(i, y)| px(y, i, 2)).collect();
        let pp = Vector2::new(k[(0, 2)], k[(1, 2)]);
        let est = estimate_shared_focal_relative_pose(&x1, &x2, &pp, &pp, None, &fast()).unwrap();
        let f = k[(0, 0)];
        assert!((est.focal / f - 1.0).abs() < 0.05, "seed {seed}: focal {} vs {f}", est.focal);
        let (roe, rte) = errors_deg(&est.pose, &clean);
        assert!(roe < 2.0 && rte < 5.0, "seed {seed}: {roe} {rte}");
    }
}

#[test]
fn repeated_correspondences_count_once() {
    // Five distinct matches, each given twenty times: five inliers at most, never 100, and the
    // pose and inlier flags of the distinct five; the same with the shared-focal solver.
    let scene = random_scene(11, 40, 0, 0.0, 0.0);
    let (x1, x2): (Vec<_>, Vec<_>) = (0..100).map(|i| (scene.px1[i % 5], scene.px2[i % 5])).unzip();
    let est = estimate_relative_pose(&x1, &x2, &scene.k1, &scene.k2, None, None, &fast()).unwrap();
    assert!(est.stats.num_inliers <= 5, "{}", est.stats.num_inliers);
    assert_eq!(est.stats.num_correspondences, 5);
    assert_eq!(est.inliers.len(), 100);
    assert!((0..100).all(|i| est.inliers[i] == est.inliers[i % 5]));
    assert_ne!(est.degeneracy, Degeneracy::None);
    // Ten distinct ones, each given ten times, with scores: the result of the ten alone.
    let (x1, x2): (Vec<_>, Vec<_>) =
        (0..100).map(|i| (scene.px1[i % 10], scene.px2[i % 10])).unzip();
    let scores: Vec<f64> = (0..100).map(|i| 1.0 - (i % 10) as f64 * 0.01).collect();
    let once = estimate_relative_pose(
        &scene.px1[..10],
        &scene.px2[..10],
        &scene.k1,
        &scene.k2,
        Some(&scores[..10]),
        None,
        &fast(),
    )
    .unwrap();
    let many = estimate_relative_pose(&x1, &x2, &scene.k1, &scene.k2, Some(&scores), None, &fast())
        .unwrap();
    assert_eq!(once.pose, many.pose);
    assert_eq!(once.stats.num_inliers, many.stats.num_inliers);
    let pp = Vector2::new(scene.k1[(0, 2)], scene.k1[(1, 2)]);
    let (x1, x2): (Vec<_>, Vec<_>) = (0..140).map(|i| (scene.px1[i % 7], scene.px2[i % 7])).unzip();
    if let Ok(f) = estimate_shared_focal_relative_pose(&x1, &x2, &pp, &pp, None, &fast()) {
        assert!(f.stats.num_inliers <= 7 && f.inliers.len() == 140);
    }
}

/// A digest of everything a run returns that the loop decides: the pose's and focal's bits,
/// the inlier flags, the iteration and refinement counts and the score's bits.
fn digest(pose: &RelativePose, focal: f64, inliers: &[bool], stats: &RansacStats) -> u64 {
    let mut words: Vec<u64> =
        pose.q_wxyz().iter().chain(pose.t().iter()).map(|v| v.to_bits()).collect();
    words.extend([focal.to_bits(), stats.model_score.to_bits()]);
    words.extend([stats.iterations, stats.refinements, stats.num_inliers].map(|v| v as u64));
    words.extend(inliers.iter().map(|&b| u64::from(b)));
    words.iter().fold(0, |h, w| crate::rng::hash64(h ^ w))
}

#[test]
fn seeded_problems_give_pinned_outputs() {
    // Pinned on 2026-12-22 before the two LO-RANSAC loops became one: the loop must decide
    // exactly as before (calibrated with and without PROSAC scores, with a prior, and shared
    // focal). Re-pinned on 2026-12-25 when the root finder, the five-point elimination and the
    // MSAC sum changed in their last bits.
    let mut got = Vec::new();
    for (seed, kind, outliers) in [(401u64, 0u8, 0.3), (402, 1, 0.6), (403, 2, 0.5)] {
        let s = random_scene(seed, 300, kind, 0.5, outliers);
        let scores: Vec<f64> = (0..s.px1.len())
            .map(|i| if s.inlier[i] { 1.0 } else { 0.3 } + (i % 7) as f64 * 0.01)
            .collect();
        for (with_scores, with_prior) in [(false, false), (true, false), (false, true)] {
            let prior = with_prior.then(|| prior_of(&s, 2.0, 3.0));
            let e = estimate_relative_pose(
                &s.px1,
                &s.px2,
                &s.k1,
                &s.k2,
                with_scores.then_some(&scores[..]),
                prior.as_ref(),
                &fast(),
            )
            .unwrap();
            got.push(digest(&e.pose, 0.0, &e.inliers, &e.stats));
        }
        let mut k = s.k1;
        k[(1, 1)] = k[(0, 0)];
        let x = |ys: &[Vector3<f64>]| -> Vec<Vector2<f64>> {
            ys.iter()
                .map(|y| {
                    let p = k * y;
                    Vector2::new(p.x / p.z, p.y / p.z)
                })
                .collect()
        };
        let (x1, x2) = (x(&s.y1), x(&s.y2));
        let pp = Vector2::new(k[(0, 2)], k[(1, 2)]);
        let e = estimate_shared_focal_relative_pose(&x1, &x2, &pp, &pp, None, &fast()).unwrap();
        got.push(digest(&e.pose, e.focal, &e.inliers, &e.stats));
    }
    let pinned: [u64; 12] = [
        17295212511651434861,
        5092110982279904273,
        11956043148931117003,
        1444470553775417185,
        11584194854036458408,
        5975533238308199484,
        10447691188900334622,
        7265517383367303504,
        632112955526484331,
        14727715033954319570,
        1616772710413356540,
        4927853143882668274,
    ];
    assert_eq!(got, pinned);
}
