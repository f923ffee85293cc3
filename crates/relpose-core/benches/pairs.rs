#![allow(missing_docs)]
//! Pair generation over the DTU rig: frustum construction, exact intersection volumes and
//! relative poses for every pair (2016 pairs for 64 positions).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use relpose_core::datasets::dtu;
use relpose_core::pairs::{PairOptions, generate};
use std::hint::black_box;

fn bench_pairs(c: &mut Criterion) {
    let mut group = c.benchmark_group("pairs");
    for positions in [49usize, 64] {
        let Ok(rig) = dtu::bundled_rig(positions) else { return };
        let options = PairOptions::default().with_min_overlap(0.0);
        group.bench_with_input(BenchmarkId::from_parameter(positions), &rig, |b, rig| {
            b.iter(|| generate(black_box(rig), &options).map(|p| p.pairs.len()).unwrap_or(0))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_pairs);
criterion_main!(benches);
