//! Criterion benches of inference: preprocessing, and all pairs over a set of images with the
//! Siamese cache against naive per-pair inference, on the embedded default model.
//! Needs ONNX Runtime (found as by the CLI). `cargo bench -p relpose-core --bench infer`.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::Rgb;
use relpose_core::model::{CacheOptions, Model, ModelOptions};
use relpose_core::preprocess::{self, InputPolicy, RgbImage};

fn textured(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        Rgb([(x ^ y) as u8, (x.wrapping_mul(7) + y) as u8, (y.wrapping_mul(3)) as u8])
    })
}

fn bench_preprocess(c: &mut Criterion) {
    let mut group = c.benchmark_group("prepare_227");
    group.measurement_time(Duration::from_secs(3)).sample_size(20);
    for (w, h) in [(384u32, 384u32), (1600, 1200)] {
        let img = textured(w, h);
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("squash_{w}x{h}")),
            &img,
            |b, img| {
                b.iter(|| {
                    preprocess::prepare(black_box(img), &InputPolicy::squash(227, 227)).unwrap()
                })
            },
        );
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("shorter_crop_{w}x{h}")),
            &img,
            |b, img| {
                b.iter(|| {
                    preprocess::prepare(black_box(img), &InputPolicy::shorter_crop(227, 227, 256))
                        .unwrap()
                })
            },
        );
    }
    group.finish();
}

fn bench_pairs(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let n = 12;
    let paths: Vec<PathBuf> = (0..n)
        .map(|k| {
            let p = dir.path().join(format!("{k}.png"));
            textured(384 + k, 384).save(&p).unwrap();
            p
        })
        .collect();
    let pairs: Vec<(usize, usize)> =
        (0..n as usize).flat_map(|a| (a + 1..n as usize).map(move |b| (a, b))).collect();
    let model = Model::embedded_default(&ModelOptions::default()).unwrap();
    let mut group = c.benchmark_group("all_pairs_12_images");
    group.measurement_time(Duration::from_secs(5)).sample_size(10);
    group.bench_function(BenchmarkId::from_parameter("cached"), |b| {
        b.iter(|| {
            model
                .estimate_pairs(black_box(&paths), &pairs, &CacheOptions::default(), &|_| {})
                .unwrap()
        })
    });
    group.bench_function(BenchmarkId::from_parameter("naive"), |b| {
        b.iter(|| model.estimate_pairs_naive(black_box(&paths), &pairs).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_preprocess, bench_pairs);
criterion_main!(benches);
