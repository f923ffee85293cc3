//! `relpose pairs`: the view pairs of a dataset whose frusta overlap, with ground truth; or,
//! with `--retrieval K`, candidate pairs of an image folder (or a dataset's images) by the
//! similarity of the model's encoder embeddings, without ground truth.

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use relpose_core::datasets::colmap::{self, Covisibility};
use relpose_core::datasets::{self, DatasetError, Scene, dtu};
use relpose_core::frustum::DepthRange;
use relpose_core::pairs::{self, PairOptions, PairsError};
use relpose_core::records::{self, PairRecord, hloc};
use relpose_core::retrieval::{self, RetrievalImage, RetrievalOptions};

use super::model_args::ModelArgs;

/// Output format of pair and estimate lists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// A JSON array of records.
    Json,
    /// CSV with one row per record.
    Csv,
    /// Parquet with the CSV's columns.
    Parquet,
    /// An hloc pairs.txt: two image names a line, relative to --image-root (no poses).
    Hloc,
}

impl Format {
    /// The format to write: the one given, else the one `--out`'s extension names, else JSON
    /// ([`super::format::resolve`]: a format given and an `--out` extension naming another
    /// one are an error).
    pub fn resolve(given: Option<Self>, out: Option<&std::path::Path>) -> Result<records::Format> {
        let named = out.and_then(|o| records::Format::for_pair_output(o).ok()).map(Self::of);
        Ok(super::format::resolve(given, out, named, Self::Json)?.records())
    }

    fn of(format: records::Format) -> Self {
        match format {
            records::Format::Json => Self::Json,
            records::Format::Csv => Self::Csv,
            records::Format::Parquet => Self::Parquet,
            records::Format::Hloc => Self::Hloc,
        }
    }

    fn records(self) -> records::Format {
        match self {
            Self::Json => records::Format::Json,
            Self::Csv => records::Format::Csv,
            Self::Parquet => records::Format::Parquet,
            Self::Hloc => records::Format::Hloc,
        }
    }
}

/// Arguments of `relpose pairs`.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("dataset").required(true).args(["path", "dtu", "rig", "mvsnet", "middlebury", "bundler", "colmap", "images"])))]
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
    /// A folder of images (png, jpg) without poses, for --retrieval.
    #[arg(long, value_name = "DIR", requires = "retrieval")]
    images: Option<PathBuf>,
    /// Candidate pairs by image retrieval instead of ground-truth overlap: for every image the
    /// K most similar others by the model's encoder embedding (no ground truth in the list;
    /// intrinsics where the dataset gives them).
    #[arg(long, value_name = "K")]
    retrieval: Option<usize>,
    /// With --retrieval: up to this many images the search is exact, above it approximate (HNSW).
    #[arg(long, value_name = "N", default_value_t = retrieval::DEFAULT_EXACT_MAX)]
    exact_max: usize,
    #[command(flatten)]
    model: ModelArgs,
    /// Output format (default: by --out's extension, .csv / .parquet / .txt (hloc), else JSON).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// With an hloc list (--format hloc, --out pairs.txt): the image folder names are relative
    /// to (default: --images, else the deepest folder holding every image); read the list back
    /// with `relpose infer --pairs pairs.txt --images DIR`.
    #[arg(long, value_name = "DIR")]
    image_root: Option<PathBuf>,
    /// Output file (default: standard output).
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Leave out images that cannot be read (a COLMAP model's, or --retrieval's) instead of
    /// stopping at the first; stderr says how many.
    #[arg(long)]
    keep_going: bool,
}

/// A dataset as `relpose pairs` reads it.
struct Loaded {
    scene: Scene,
    /// The co-visibility of a COLMAP model's views (when it has points3D).
    covisibility: Option<Covisibility>,
    /// Images left out under --keep-going because they could not be read.
    unreadable: usize,
}

/// Reads a COLMAP model, saying on stderr which views have distortion and which images are
/// missing or unreadable.
fn colmap_scene(rec: colmap::Reconstruction) -> Loaded {
    for note in [rec.missing_images_note(), rec.unreadable_images_note()].into_iter().flatten() {
        eprintln!("note: {note}");
    }
    let unreadable = rec.unreadable_images.len();
    Loaded { scene: rec.scene, covisibility: rec.covisibility, unreadable }
}

/// The scene of the arguments, in the upright frame of its images (EXIF orientation applied,
/// as every image is decoded: `datasets::orientation`).
fn load_scene(args: &Args) -> Result<Loaded> {
    let mut loaded = load_stored_scene(args)?;
    loaded.scene = datasets::orientation::upright(loaded.scene)?;
    Ok(loaded)
}

fn load_stored_scene(args: &Args) -> Result<Loaded> {
    if let Some(dir) = &args.colmap {
        let rec = colmap::read_with(dir, args.keep_going)
            .with_context(|| format!("reading COLMAP model {}", dir.display()))?;
        return Ok(colmap_scene(rec));
    }
    if let Some(path) = &args.path
        && let Some(rec) = colmap::read_if_model_with(path, args.keep_going)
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
        datasets::load_stored(path)
            .map_err(|e| calibration_hint(e, "--dtu SCAN --calib DIR"))
            .with_context(|| format!("reading {}", path.display()))?
    } else {
        bail!("no dataset given")
    };
    Ok(Loaded { scene, covisibility: None, unreadable: 0 })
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
        if args.format.is_none() {
            super::outputs::check_pair_records("--out", out, &inputs)?;
        } else {
            super::outputs::check("--out", out, &inputs)?;
        }
    }
    let format = Format::resolve(args.format, args.out.as_deref())?;
    if args.image_root.is_some() && format != records::Format::Hloc {
        bail!("--image-root is for an hloc list (--format hloc or --out pairs.txt)");
    }
    if let Some(k) = args.retrieval {
        return run_retrieval(&args, k, format);
    }
    let Loaded { mut scene, covisibility, unreadable } = load_scene(&args)?;
    if args.covisibility && covisibility.is_none() {
        bail!(
            "--covisibility needs a COLMAP model with a points3D file (give it as the dataset or \
             with --colmap DIR)"
        );
    }
    if let Some(note) = colmap::distortion_note(&scene) {
        eprintln!("note: {note}");
    }
    absolute_images(&mut scene)?;
    let mut options = PairOptions::default().with_min_overlap(args.min_overlap);
    if let (Some(near), Some(far)) = (args.near, args.far) {
        options = options.with_depth_range(DepthRange { near, far });
    }
    let set = match covisibility.filter(|_| args.covisibility) {
        Some(cov) => relpose_core::pairs::covisible(&scene, &cov, args.min_overlap)
            .context("computing co-visible pairs")?,
        None => pairs::generate(&scene, &options)
            .map_err(depth_range_hint)
            .context("computing pairs")?,
    };
    if let Some(note) = set.no_baseline_note(&scene) {
        eprintln!("note: {note}");
    }
    eprintln!(
        "{}: {}, {} with {} overlap >= {}",
        scene.name,
        super::count(scene.views.len(), "view"),
        super::count(set.pairs.len(), "pair"),
        if args.covisibility { "co-visibility" } else { "frustum" },
        args.min_overlap
    );
    write_list(&args, set.pairs.iter().map(PairRecord::from).collect(), format)?;
    match unreadable {
        0 => Ok(()),
        count => Err(super::ImagesSkipped { count, total: scene.views.len() }.into()),
    }
}

/// Writes the pair list to --out (or stdout) in `format`; an hloc list names its images relative
/// to --image-root, --images or the folder holding them all, which stderr names.
fn write_list(args: &Args, pairs: Vec<PairRecord>, format: records::Format) -> Result<()> {
    let pairs = if format == records::Format::Hloc {
        let root = match args.image_root.as_ref().or(args.images.as_ref()) {
            Some(dir) => Some(
                std::fs::canonicalize(dir)
                    .with_context(|| format!("resolving {}", dir.display()))?,
            ),
            None => hloc::common_folder(&pairs),
        };
        match root {
            Some(root) => {
                eprintln!(
                    "note: the hloc list names images relative to {0} (read it back with \
                     --images {0})",
                    root.display()
                );
                hloc::relative_to(&pairs, &root)
            }
            None => pairs,
        }
    } else {
        pairs
    };
    records::write_pair_records(args.out.as_deref(), &pairs, format)
        .context("writing the pair list")
}

/// Absolute image paths, so that the list works from any folder.
fn absolute_images(scene: &mut Scene) -> Result<()> {
    for view in &mut scene.views {
        if let Some(image) = &view.image {
            view.image = Some(
                std::fs::canonicalize(image)
                    .with_context(|| format!("resolving {}", image.display()))?,
            );
        }
    }
    Ok(())
}

/// `relpose pairs --retrieval K`: candidate pairs of `--images DIR` or of a dataset's images.
fn run_retrieval(args: &Args, k: usize, format: records::Format) -> Result<()> {
    let (name, images) = match &args.images {
        Some(dir) => {
            let dir = std::fs::canonicalize(dir)
                .with_context(|| format!("resolving {}", dir.display()))?;
            let images = retrieval::list_images(&dir).context("listing the images")?;
            let name = dir.file_name().map_or_else(String::new, |n| n.to_string_lossy().into());
            (name, RetrievalImage::from_paths(images).context("the folder's images")?)
        }
        None => {
            let mut scene = load_scene(args)?.scene;
            absolute_images(&mut scene)?;
            (
                scene.name.clone(),
                RetrievalImage::from_scene(&scene).context("the dataset's images")?,
            )
        }
    };
    let model = args.model.load()?;
    let options =
        RetrievalOptions::new(k).with_exact_max(args.exact_max).with_keep_going(args.keep_going);
    let retrieved = retrieval::retrieve_pairs(&model, &name, &images, &options)
        .context("retrieving candidate pairs")?;
    if let Some(note) = retrieved.skipped_note(images.len()) {
        eprintln!("note: {note}");
    }
    let pairs = retrieved.pairs;
    eprintln!(
        "{name}: {} images, {} candidate pairs ({} search, K = {k})",
        images.len() - retrieved.skipped.len(),
        pairs.len(),
        if images.len() <= args.exact_max { "exact" } else { "approximate" }
    );
    write_list(args, pairs, format)?;
    match retrieved.skipped.len() {
        0 => Ok(()),
        count => Err(super::ImagesSkipped { count, total: images.len() }.into()),
    }
}
