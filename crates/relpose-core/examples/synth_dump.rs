//! Writes a contact sheet of each rig to /tmp (development aid).
use relpose_core::ImageSize;
use relpose_core::synth::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "/tmp/synth".into());
    std::fs::create_dir_all(&out)?;
    for (name, family, rig) in [
        ("dtu49", Family::Object, RigChoice::Dtu49),
        ("ring", Family::Object, RigChoice::Ring),
        ("cap", Family::Object, RigChoice::Cap),
        ("free", Family::Free, RigChoice::Random),
    ] {
        let cfg = SynthConfig::default().with_family(family).with_rig(rig).with_size(ImageSize::new(200, 150)).with_textureless_share(0.25);
        let sampler = SceneSampler::new(cfg)?;
        let samples = sampler.batch(0, 8)?;
        for s in &samples {
            println!("{name} {} tex {} base {:.3} rot {:.1}", s.index, s.tag.textured, s.tag.baseline, s.tag.rotation_deg);
        }
        contact_sheet(&samples, 2).save(format!("{out}/{name}.png"))?;
    }
    Ok(())
}
