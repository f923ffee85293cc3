//! Rendering speed of the synthetic pair generator: `cargo bench -p relpose-core --bench synth`.
//!
//! Reports images per second (each sample is two images) for batches at 227x227, the size
//! the network is trained at, for each family.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use relpose_core::ImageSize;
use relpose_core::synth::{Family, SceneSampler, SynthConfig};
use std::hint::black_box;

fn bench_synth(c: &mut Criterion) {
    let mut group = c.benchmark_group("synth_227x227");
    group.sample_size(10);
    const PAIRS: usize = 32;
    group.throughput(Throughput::Elements(2 * PAIRS as u64));
    for (name, family) in
        [("object", Family::Object), ("free", Family::Free), ("mixed", Family::Mixed)]
    {
        let Ok(sampler) = SceneSampler::new(
            SynthConfig::default().with_family(family).with_size(ImageSize::new(227, 227)),
        ) else {
            continue;
        };
        let mut start = 0u64;
        group.bench_with_input(BenchmarkId::from_parameter(name), &sampler, |b, s| {
            b.iter(|| {
                start += PAIRS as u64;
                black_box(s.batch(start, PAIRS).map(|v| v.len()).unwrap_or(0))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_synth);
criterion_main!(benches);
