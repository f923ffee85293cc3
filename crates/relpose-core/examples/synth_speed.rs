//! Quick timing of the synthetic generator (development aid; the criterion bench is
//! `benches/synth.rs`): `cargo run --release -p relpose-core --example synth_speed [threads]`.
use relpose_core::ImageSize;
use relpose_core::synth::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ss: u32 = std::env::var("SS").ok().and_then(|v| v.parse().ok()).unwrap_or(2);
    let flat: f64 = std::env::var("FLAT").ok().and_then(|v| v.parse().ok()).unwrap_or(0.3);
    for family in [Family::Object, Family::Free] {
        let sampler = SceneSampler::new(
            SynthConfig::default()
                .with_family(family)
                .with_size(ImageSize::new(227, 227))
                .with_supersample(ss)
                .with_textureless_share(flat),
        )?;
        sampler.batch(0, 4)?;
        let n: usize = std::env::var("N").ok().and_then(|v| v.parse().ok()).unwrap_or(64);
        let t = std::time::Instant::now();
        let v = sampler.batch(1000, n)?;
        let dt = t.elapsed().as_secs_f64();
        println!(
            "{family:?}: {} images in {dt:.2}s = {:.1} images/s ({} threads)",
            2 * v.len(),
            2.0 * v.len() as f64 / dt,
            rayon::current_num_threads()
        );
    }
    Ok(())
}
