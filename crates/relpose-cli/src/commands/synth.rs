//! `relpose synth`: writes a synthetic scan in the DTU native layout, and/or a contact
//! sheet of sample pairs of each family.
//!
//! The scan is `OUT/Calibration/cal18/pos_XXX.txt` (one `P = K [R | t]` per view, for the
//! written images, so any tool can use them together), `OUT/Calibration/cal18/image_size.txt`
//! (that size, which tells `datasets::dtu::load_scan` not to rescale from DTU's 1600x1200)
//! and `OUT/Rectified/scanN/rect_XXX_3_r5000.png`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use relpose_core::ImageSize;
use relpose_core::datasets::dtu::{IMAGE_SIZE_FILE, Light};
use relpose_core::synth::{
    Family, RigChoice, RigKind, SceneSampler, SynthConfig, contact_sheet, write_png,
};

/// The most pairs per family on a contact sheet.
pub const MAX_SHEET_PAIRS: usize = 32;

/// Arguments of `relpose synth`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder to write the scan to (DTU layout); optional with --contact-sheet. It must be
    /// empty or new, unless --force.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write into --out even when it holds files (files of the same names are replaced).
    #[arg(long)]
    force: bool,
    /// Camera rig of the scan: dtu49, dtu64, ring, cap, free, forward (cameras along one
    /// heading, as a car drives) or handheld.
    #[arg(long, default_value = "dtu49")]
    rig: String,
    /// Image size WxH of the written images: at most 65535 a side and 100 megapixels in all
    /// (RELPOSE_MAX_IMAGE_PIXELS overrides the latter).
    #[arg(long, default_value = "400x300")]
    size: ImageSize,
    /// Seed of the random scene.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scan number N of the folder Rectified/scanN.
    #[arg(long, default_value_t = 1)]
    scan: u32,
    /// A folder of photographs (.png/.jpg) to use as textures besides the procedural ones.
    #[arg(long)]
    textures: Option<PathBuf>,
    /// Make the scene textureless (one albedo per surface, shading only).
    #[arg(long)]
    textureless: bool,
    /// Light index of the written file names (rect_XXX_{light}_r5000.png) or 'max'
    /// (rect_XXX_max.png).
    #[arg(long, default_value = "3")]
    light: Light,
    /// Add sensor noise.
    #[arg(long)]
    noise: bool,
    /// Rays per pixel per axis on edges, 1-8.
    #[arg(long, default_value_t = 2)]
    supersample: u32,
    /// Also write a contact sheet (PNG) of sample pairs of every family to this file.
    #[arg(long)]
    contact_sheet: Option<PathBuf>,
    /// Pairs per family on the contact sheet, 1-32.
    #[arg(long, default_value_t = 4, value_parser = parse_sheet_pairs)]
    sheet_pairs: usize,
}

fn parse_sheet_pairs(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_SHEET_PAIRS).contains(&n) => Ok(n),
        _ => Err(format!("must be a whole number from 1 to {MAX_SHEET_PAIRS}, got '{s}'")),
    }
}

/// Refuses to write into a folder that holds anything, unless `force`.
fn check_out_folder(out: &Path, force: bool) -> anyhow::Result<()> {
    if out.exists() && !out.is_dir() {
        bail!("--out {} is a file, not a folder", out.display());
    }
    if force || !out.is_dir() {
        return Ok(());
    }
    let mut entries =
        std::fs::read_dir(out).with_context(|| format!("reading the folder {}", out.display()))?;
    if entries.next().is_some() {
        bail!(
            "--out {} is not empty: give an empty or new folder, or --force to write into it \
             (files of the same names are replaced)",
            out.display()
        );
    }
    Ok(())
}

/// Runs `relpose synth`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.out.is_none() && args.contact_sheet.is_none() {
        bail!("nothing to do: give --out DIR and/or --contact-sheet FILE.png");
    }
    if let Some(out) = &args.out {
        check_out_folder(out, args.force)?;
    }
    let rig: RigKind = args.rig.parse()?;
    let config = SynthConfig::default()
        .with_seed(args.seed)
        .with_size(args.size)
        .with_textureless_share(if args.textureless { 1.0 } else { 0.0 })
        .with_noise(args.noise)
        .with_supersample(args.supersample)
        .with_textures_dir(args.textures.clone());
    let sampler = SceneSampler::new(config.clone()).context("setting up the generator")?;
    if let Some(out) = &args.out {
        let views = write_scan(&sampler, rig, out, args.scan, args.light)?;
        eprintln!(
            "wrote {views} views of a synthetic {} scan ({}, {}) to {}",
            rig.as_str(),
            args.size,
            if args.textureless { "textureless" } else { "textured" },
            out.display()
        );
    }
    if let Some(sheet) = &args.contact_sheet {
        write_contact_sheet(&config, sampler.bank(), sheet, args.sheet_pairs)?;
        eprintln!("wrote contact sheet {}", sheet.display());
    }
    Ok(())
}

/// Renders a scan of rig `rig` and writes it in the DTU layout; returns the view count. Views
/// are rendered and written one at a time (each render is parallel), so memory holds one.
pub fn write_scan(
    sampler: &SceneSampler,
    rig: RigKind,
    out: &Path,
    scan: u32,
    light: Light,
) -> anyhow::Result<usize> {
    let calib = out.join("Calibration").join("cal18");
    let images = out.join("Rectified").join(format!("scan{scan}"));
    for dir in [&calib, &images] {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let scene = sampler.scan(rig, u64::from(scan)).context("building the scene")?;
    let size = sampler.config().size;
    let size_file = calib.join(IMAGE_SIZE_FILE);
    let size_text = format!(
        "# relpose synth: the pos_XXX.txt matrices are for images of this width and height\n{} {}\n",
        size.width, size.height
    );
    std::fs::write(&size_file, size_text)
        .with_context(|| format!("writing {}", size_file.display()))?;
    for view in 0..scene.shots.len() {
        let (image, camera) = sampler
            .render_scan_view(&scene, u64::from(scan), view)
            .context("rendering the scan")?;
        let position = view + 1;
        // The camera the image was rendered with: P for the written image size.
        let p = camera.projection();
        let mut text = String::new();
        for r in 0..3 {
            let row: Vec<String> = (0..4).map(|c| format!("{}", p[(r, c)])).collect();
            let _ = writeln!(text, "{}", row.join(" "));
        }
        let pos_file = calib.join(format!("pos_{position:03}.txt"));
        std::fs::write(&pos_file, text)
            .with_context(|| format!("writing {}", pos_file.display()))?;
        let png = images.join(light.file_name(position));
        write_png(&image, &png)?;
    }
    Ok(scene.shots.len())
}

/// Writes a grid of `pairs` sample pairs of each family/rig (DTU-49, ring, cap, free,
/// forward, handheld; the
/// last pair of each row is textureless).
pub fn write_contact_sheet(
    config: &SynthConfig,
    bank: &std::sync::Arc<relpose_core::synth::TextureBank>,
    path: &Path,
    pairs: usize,
) -> anyhow::Result<()> {
    if !(1..=MAX_SHEET_PAIRS).contains(&pairs) {
        bail!("a contact sheet has 1 to {MAX_SHEET_PAIRS} pairs per family, not {pairs}");
    }
    let mut samples = Vec::new();
    for (family, rig) in [
        (Family::Object, RigChoice::Dtu49),
        (Family::Object, RigChoice::Ring),
        (Family::Object, RigChoice::Cap),
        (Family::Free, RigChoice::Random),
        (Family::Forward, RigChoice::Random),
        (Family::Handheld, RigChoice::Random),
    ] {
        let textured = config
            .clone()
            .with_family(family)
            .with_rig(rig)
            .with_textureless_share(0.0)
            .with_size(ImageSize::new(200, 150));
        let sampler = SceneSampler::with_bank(textured.clone(), bank.clone())?;
        samples.extend(sampler.batch(0, pairs.saturating_sub(1).max(1))?);
        if pairs > 1 {
            let flat = SceneSampler::with_bank(textured.with_textureless_share(1.0), bank.clone())?;
            samples.extend(flat.batch(100, 1)?);
        }
    }
    write_png(&contact_sheet(&samples, pairs), path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use relpose_core::datasets::dtu;

    #[test]
    fn scans_round_trip_through_the_dtu_reader() {
        let dir = tempfile::tempdir().unwrap();
        let config = SynthConfig::default()
            .with_size(ImageSize::new(120, 90))
            .with_procedural_textures(4)
            .with_noise(false);
        let sampler = SceneSampler::new(config).unwrap();
        for (rig, n) in [(RigKind::Dtu49, 49), (RigKind::Ring, 49), (RigKind::Free, 49)] {
            let out = dir.path().join(rig.as_str());
            assert_eq!(write_scan(&sampler, rig, &out, 7, Light::Index(3)).unwrap(), n);
            let loaded =
                dtu::load_scan(&out.join("Rectified/scan7"), None, Some(Light::Index(3))).unwrap();
            assert_eq!(loaded.views.len(), n);
            let scene = sampler.scan(rig, 7).unwrap();
            for (view, shot) in loaded.views.iter().zip(&scene.shots) {
                assert_eq!(view.image_size, ImageSize::new(120, 90));
                let expected = shot.camera_for(ImageSize::new(120, 90));
                let dk = (view.camera.k - expected.k).abs().max();
                assert!(dk < 1e-6 * expected.k[(0, 0)], "{rig:?}: K differs by {dk}");
                assert!(view.camera.pose.rotation.angle_to(&expected.pose.rotation) < 1e-9);
                let dc = (view.camera.center() - expected.center()).norm();
                assert!(
                    dc < 1e-6 * expected.center().norm().max(1.0),
                    "{rig:?}: centre differs by {dc}"
                );
            }
            // The matrices are for the written images as they are: no rescaling needed.
            let calib = out.join("Calibration/cal18");
            assert_eq!(dtu::calibration_size(&calib).unwrap(), ImageSize::new(120, 90));
            for (i, shot) in scene.shots.iter().enumerate() {
                let raw = dtu::read_camera(&dtu::position_file(&calib, i + 1)).unwrap();
                let expected = shot.camera_for(ImageSize::new(120, 90));
                let dk = (raw.k - expected.k).abs().max();
                assert!(dk < 1e-6 * expected.k[(0, 0)], "{rig:?}: pos file K differs by {dk}");
            }
            // The images are the rendered ones.
            let rendered = sampler.render_scan(&scene, 7).unwrap();
            let first =
                image::open(out.join("Rectified/scan7/rect_001_3_r5000.png")).unwrap().to_rgb8();
            assert_eq!(first, rendered[0].0);
        }
    }

    #[test]
    fn the_demo_scan_loads_with_the_dtu_rig() {
        let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/demo_scan");
        let rig = relpose_core::synth::rig::dtu_rig().unwrap();
        for scan in ["scan1", "scan2"] {
            let loaded =
                dtu::load_scan(&demo.join("Rectified").join(scan), None, Some(Light::Index(3)))
                    .unwrap();
            assert_eq!(loaded.views.len(), 49);
            for (view, cam) in loaded.views.iter().zip(&rig.cameras) {
                assert_eq!(view.image_size, ImageSize::new(400, 300));
                let expected = cam.resized(dtu::CALIBRATION_SIZE, view.image_size);
                assert!((view.camera.k - expected.k).abs().max() < 1e-6);
                assert!(view.camera.pose.rotation.angle_to(&expected.pose.rotation) < 1e-9);
            }
        }
    }

    #[test]
    fn out_folders_with_files_need_force() {
        let dir = tempfile::tempdir().unwrap();
        check_out_folder(&dir.path().join("new"), false).unwrap();
        check_out_folder(dir.path(), false).unwrap();
        std::fs::write(dir.path().join("keep.txt"), "mine").unwrap();
        let err = check_out_folder(dir.path(), false).unwrap_err().to_string();
        assert!(err.contains("not empty") && err.contains("--force"), "{err}");
        check_out_folder(dir.path(), true).unwrap();
        assert!(check_out_folder(&dir.path().join("keep.txt"), true).is_err());
    }

    #[test]
    fn sheet_pairs_are_bounded() {
        assert_eq!(parse_sheet_pairs("4"), Ok(4));
        assert!(parse_sheet_pairs("0").is_err());
        assert!(parse_sheet_pairs("1000000").unwrap_err().contains("1 to 32"));
    }

    #[test]
    fn sizes_parse() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let size = |s: &str| {
            <Cli as clap::Parser>::try_parse_from(["synth", "--size", s]).map(|c| c.args.size)
        };
        assert_eq!(size("400x300").unwrap(), ImageSize::new(400, 300));
        for bad in ["400", "0x3", "ax3"] {
            let err = size(bad).err().unwrap().to_string();
            assert!(err.contains(&format!("image size \"{bad}\" is invalid")), "{err}");
        }
    }
}
