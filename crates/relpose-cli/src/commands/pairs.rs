//! `relpose pairs`: the view pairs of a dataset whose frusta overlap, with ground truth.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use relpose_core::datasets::colmap::{self, Covisibility};
use relpose_core::datasets::{self, DatasetError, Scene, dtu};
use relpose_core::frustum::DepthRange;
use relpose_core::pairs::{self, PairOptions, PairsError};

/// Output format of pair and estimate lists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// A JSON array of records.
    Json,
    /// CSV with one row per record.
    Csv,
}

/// Arguments of `relpose pairs`.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("dataset").required(true).args(["path", "dtu", "rig", "mvsnet", "middlebury", "bundler", "colmap"])))]
pub struct Args {
    /// A dataset folder (or Middlebury *_par.txt) whose layout is detected.
    path: Option<PathBuf>,
    /// A DTU scan folder (`Rectified/scanN`); calibration two levels up unless --calib.
    #[arg(long, value_name = "DIR")]
    dtu: Option<PathBuf>,
    /// The DTU calibration folder (`Calibration/cal18`) for --dtu.
    #[arg(long, value_name = "DIR")]
    calib: Option<PathBuf>,
    /// DTU lighting: 0-6 or max (default: max if present, else 3, else any other).
    #[arg(long)]
    light: Option<dtu::Light>,
    /// The DTU rig without images (use with --positions): from a calibration folder, or
    /// the calibration shipped with relpose when no folder is given.
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    rig: Option<Option<PathBuf>>,
    /// Number of rig positions for --rig (49 or 64).
    #[arg(long, default_value_t = 49)]
    positions: usize,
    /// An MVSNet folder (cams/, images/, pair.txt).
    #[arg(long, value_name = "DIR")]
    mvsnet: Option<PathBuf>,
    /// A Middlebury *_par.txt file.
    #[arg(long, value_name = "FILE")]
    middlebury: Option<PathBuf>,
    /// A Bundler v0.3 / 1DSfM folder (list.txt + gt_bundle.out or bundle.out).
    #[arg(long, value_name = "DIR")]
    bundler: Option<PathBuf>,
    /// A COLMAP sparse model folder (cameras, images, points3D as .txt or .bin), or a project
    /// folder with sparse/0.
    #[arg(long, value_name = "DIR")]
    colmap: Option<PathBuf>,
    /// Overlap from the co-visibility of a COLMAP model's points3D tracks (points both views see
    /// over the smaller view's point count) instead of frustum overlap.
    #[arg(long)]
    covisibility: bool,
    /// Keep pairs whose frustum overlap (intersection over the smaller frustum) is at least this.
    #[arg(long, default_value_t = pairs::DEFAULT_MIN_OVERLAP)]
    min_overlap: f64,
    /// Near plane of every frustum (dataset units), overriding the dataset's depth range.
    /// Accepted: 1e-9 <= near < far <= 1e12 with far / near <= 1e9.
    #[arg(long, requires = "far")]
    near: Option<f64>,
    /// Far plane of every frustum (dataset units).
    #[arg(long, requires = "near")]
    far: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Json)]
    format: Format,
    /// Output file (default: standard output).
    #[arg(long, short)]
    out: Option<PathBuf>,
}

/// Reads a COLMAP model, saying on stderr which views have distortion and which images are
/// missing; returns the scene and the co-visibility of its views (when it has points3D).
fn colmap_scene(rec: colmap::Reconstruction) -> (Scene, Option<Covisibility>) {
    if let Some(note) = rec.missing_images_note() {
        eprintln!("note: {note}");
    }
    (rec.scene, rec.covisibility)
}

fn load_scene(args: &Args) -> Result<(Scene, Option<Covisibility>)> {
    if let Some(dir) = &args.colmap {
        let rec =
            colmap::read(dir).with_context(|| format!("reading COLMAP model {}", dir.display()))?;
        return Ok(colmap_scene(rec));
    }
    if let Some(path) = &args.path
        && let Some(rec) = colmap::read_if_model(path)
            .with_context(|| format!("reading COLMAP model {}", path.display()))?
    {
        return Ok(colmap_scene(rec));
    }
    let scene = if let Some(dir) = &args.dtu {
        dtu::load_scan(dir, args.calib.as_deref(), args.light)
            .map_err(|e| calibration_hint(e, "--calib DIR"))
            .with_context(|| format!("reading DTU scan {}", dir.display()))?
    } else if let Some(rig) = &args.rig {
        match rig {
            Some(dir) => dtu::load_rig(dir, args.positions)
                .with_context(|| format!("reading DTU rig {}", dir.display()))?,
            None => dtu::bundled_rig(args.positions).context("reading the bundled DTU rig")?,
        }
    } else if let Some(dir) = &args.mvsnet {
        datasets::mvsnet::load(dir)
            .with_context(|| format!("reading MVSNet folder {}", dir.display()))?
    } else if let Some(file) = &args.middlebury {
        datasets::middlebury::load(file)
            .with_context(|| format!("reading Middlebury file {}", file.display()))?
    } else if let Some(dir) = &args.bundler {
        datasets::bundler::load(dir)
            .with_context(|| format!("reading Bundler folder {}", dir.display()))?
    } else if let Some(path) = &args.path {
        datasets::load(path)
            .map_err(|e| calibration_hint(e, "--dtu SCAN --calib DIR"))
            .with_context(|| format!("reading {}", path.display()))?
    } else {
        bail!("no dataset given")
    };
    Ok((scene, None))
}

/// A dataset error, saying which flags name the calibration folder when that is what is
/// missing (the core says only what was wrong).
fn calibration_hint(e: DatasetError, flags: &str) -> anyhow::Error {
    match e {
        DatasetError::NoCalibration { .. } => anyhow!("{e} (give it with {flags})"),
        e => e.into(),
    }
}

/// A pairs error, saying which flags give a depth range where that is the fix.
fn depth_range_hint(e: PairsError) -> anyhow::Error {
    match e {
        PairsError::NoDepthRange { .. } => anyhow!("{e}; give one with --near and --far"),
        PairsError::InvalidGivenDepthRange { .. } => anyhow::Error::new(e).context("--near/--far"),
        e => e.into(),
    }
}

/// Runs `relpose pairs`.
pub fn run(args: Args) -> Result<()> {
    if let Some(out) = &args.out {
        let inputs: Vec<(&str, &std::path::Path)> = [&args.path, &args.middlebury]
            .into_iter()
            .flatten()
            .map(|p| ("input", p.as_path()))
            .collect();
        super::outputs::check("--out", out, &inputs)?;
    }
    let (mut scene, covisibility) = load_scene(&args)?;
    if args.covisibility && covisibility.is_none() {
        bail!(
            "--covisibility needs a COLMAP model with a points3D file (give it as the dataset or \
             with --colmap DIR)"
        );
    }
    if let Some(note) = colmap::distortion_note(&scene) {
        eprintln!("note: {note}");
    }
    // Absolute image paths, so that the list works from any folder.
    for view in &mut scene.views {
        if let Some(image) = &view.image {
            view.image = Some(
                std::fs::canonicalize(image)
                    .with_context(|| format!("resolving {}", image.display()))?,
            );
        }
    }
    let mut options = PairOptions::default().with_min_overlap(args.min_overlap);
    if let (Some(near), Some(far)) = (args.near, args.far) {
        options = options.with_depth_range(DepthRange { near, far });
    }
    let set = match covisibility.filter(|_| args.covisibility) {
        Some(cov) => cov.pairs(&scene, args.min_overlap).context("computing co-visible pairs")?,
        None => pairs::generate(&scene, &options)
            .map_err(depth_range_hint)
            .context("computing pairs")?,
    };
    if let Some(note) = set.no_baseline_note(&scene) {
        eprintln!("note: {note}");
    }
    eprintln!(
        "{}: {} views, {} pairs with {} overlap >= {}",
        scene.name,
        scene.views.len(),
        set.pairs.len(),
        if args.covisibility { "co-visibility" } else { "frustum" },
        args.min_overlap
    );
    relpose_core::records::write_pairs(args.out.as_deref(), &set.pairs, args.format == Format::Csv)
        .context("writing the pair list")
}
