#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]
//! Two-view geometry: one five-point call, and robust estimation of a relative pose from
//! 2000 matches with 50 % outliers (0.5 px noise), with PoseLib's default RANSAC settings.
//! `benches/geometry_vs_poselib.py` times PoseLib on the same kind of data in one run.

use criterion::{Criterion, criterion_group, criterion_main};
use relpose_core::geometry::{RansacOptions, essential, estimate_relative_pose};
use relpose_core::nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};
use relpose_core::rng::Rng;
use std::hint::black_box;

struct Data {
    x1: Vec<Vector2<f64>>,
    x2: Vec<Vector2<f64>>,
    k: Matrix3<f64>,
}

/// An orbit of 30 degrees about a scene 6 m away, 800 px focal, 640x480 images.
fn scene(seed: u64, n: usize, outliers: f64, noise: f64) -> Data {
    let mut rng = Rng::new(seed, 1);
    let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
    let target = Vector3::new(0.0, 0.0, 6.0);
    let orbit = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.1, 1.0, 0.05)), 0.5);
    let c2 = target + orbit * (-target);
    let r = orbit.inverse().into_inner();
    let t = -(r * c2);
    let ki = k.try_inverse().unwrap();
    let (mut x1, mut x2) = (Vec::with_capacity(n), Vec::with_capacity(n));
    while x1.len() < n {
        let u = Vector3::new(rng.range(0.0, 640.0), rng.range(0.0, 480.0), 1.0);
        let p = ki * u * rng.range(4.0, 8.0);
        let q = k * (r * p + t);
        let v = Vector2::new(q.x / q.z, q.y / q.z);
        if q.z <= 0.0 || !(0.0..640.0).contains(&v.x) || !(0.0..480.0).contains(&v.y) {
            continue;
        }
        let v = if rng.chance(outliers) {
            Vector2::new(rng.range(0.0, 640.0), rng.range(0.0, 480.0))
        } else {
            v
        };
        x1.push(Vector2::new(u.x + noise * rng.normal(), u.y + noise * rng.normal()));
        x2.push(Vector2::new(v.x + noise * rng.normal(), v.y + noise * rng.normal()));
    }
    Data { x1, x2, k }
}

fn bench_five_point(c: &mut Criterion) {
    let d = scene(1, 5, 0.0, 0.0);
    let ki = d.k.try_inverse().unwrap();
    let y = |p: &Vector2<f64>| ki * Vector3::new(p.x, p.y, 1.0);
    let a: [Vector3<f64>; 5] = std::array::from_fn(|i| y(&d.x1[i]));
    let b: [Vector3<f64>; 5] = std::array::from_fn(|i| y(&d.x2[i]));
    c.bench_function("geometry/five_point", |bch| {
        bch.iter(|| essential::five_point(black_box(&a), black_box(&b)).len())
    });
    // As RANSAC calls it: without the root polishing.
    c.bench_function("geometry/five_point_unpolished", |bch| {
        bch.iter(|| essential::five_point_with(black_box(&a), black_box(&b), false).len())
    });
}

fn bench_ransac(c: &mut Criterion) {
    let opts = RansacOptions::default();
    let mut group = c.benchmark_group("geometry");
    group.sample_size(10);
    // 80 % outliers: about 100000 samples, where the minimal solver dominates.
    for (seed, n, outliers, name) in [
        (2, 2000, 0.5, "estimate_relative_pose/2000_matches_50pct_outliers"),
        (3, 1000, 0.8, "estimate_relative_pose/1000_matches_80pct_outliers"),
    ] {
        let d = scene(seed, n, outliers, 0.5);
        group.bench_function(name, |bch| {
            bch.iter(|| {
                estimate_relative_pose(
                    black_box(&d.x1),
                    black_box(&d.x2),
                    &d.k,
                    &d.k,
                    None,
                    None,
                    &opts,
                )
                .map(|e| e.stats.num_inliers)
                .unwrap_or(0)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_five_point, bench_ransac);
criterion_main!(benches);
