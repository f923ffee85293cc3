//! `relpose export-colmap`: relpose's pairs for COLMAP. Either a COLMAP database (cameras,
//! images, keypoints, matches and two-view geometries, estimated here from a pair list: what
//! COLMAP's mapper reads), or estimated relative poses as text two-view geometries.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use relpose_core::export::{colmap, colmap_database};
use relpose_core::pipeline::{PairListOptions, RunControl};
use relpose_core::records;

use super::method_args::{MethodArgs, warn_about};
use super::model_args::{ModelArgs, images_dir, progress_bar, report_failures, update};
use super::{interrupt, outputs};

/// What `export-colmap` writes.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// A COLMAP database (SQLite) that COLMAP's mapper reads; estimated from --pairs.
    Database,
    /// Text two-view geometries of --estimates (docs/FORMATS.md).
    Text,
}

impl Format {
    /// The format `out`'s extension names: `.db`, `.sqlite`, `.sqlite3` a database, `.txt`
    /// text; none for other extensions.
    fn of_extension(out: &Path) -> Option<Self> {
        let ext = out.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "db" | "sqlite" | "sqlite3" => Some(Self::Database),
            "txt" => Some(Self::Text),
            _ => None,
        }
    }
}

/// The format given, else the one `out`'s extension names, else text; a format given and an
/// extension naming the other are an error.
fn resolve(given: Option<Format>, out: &Path) -> Result<Format> {
    super::format::resolve(given, Some(out), Format::of_extension(out), Format::Text)
}

/// Arguments of `relpose export-colmap`.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  \
    relpose export-colmap --pairs pairs.txt --images photos --out database.db\n  \
    relpose export-colmap --estimates estimates.json --pairs pairs.json --out geometries.txt")]
pub struct Args {
    /// The pair list: estimated here for a database; for text, its intrinsics give each
    /// pair's F (without it, F is written as nan).
    #[arg(help_heading = "Input", long, value_name = "FILE")]
    pairs: Option<PathBuf>,
    /// Folder relative image paths of the pair list are relative to (default: the list's
    /// folder).
    #[arg(help_heading = "Input", long = "images", value_name = "DIR", requires = "pairs")]
    images_dir: Option<PathBuf>,
    /// Text only: estimate records (`relpose infer --pairs`, `relpose eval`, the baselines),
    /// JSON, CSV or Parquet. A database needs the matches, which records do not hold.
    #[arg(help_heading = "Input", long, value_name = "FILE")]
    estimates: Option<PathBuf>,
    /// COLMAP's image folder: images are named relative to it (database default: the folder
    /// that holds every image; text default: by file name).
    #[arg(help_heading = "Output", long, value_name = "DIR")]
    image_root: Option<PathBuf>,
    /// The file to write: `database.db` (a COLMAP database) or a text file (two-view
    /// geometries; docs/FORMATS.md).
    #[arg(help_heading = "Output", long, short)]
    out: PathBuf,
    /// What to write (default: by --out's extension, .db / .sqlite a database, else text).
    #[arg(help_heading = "Output", long, value_enum)]
    format: Option<Format>,
    /// Database: skip unreadable images (their pairs get no matches) instead of stopping.
    #[arg(help_heading = "Pair lists", long, requires = "pairs")]
    keep_going: bool,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    method: MethodArgs,
}

/// Runs `relpose export-colmap`.
pub fn run(args: Args) -> Result<()> {
    match resolve(args.format, &args.out)? {
        Format::Text => run_text(&args),
        Format::Database => run_database(&args),
    }
}

/// Text two-view geometries of `--estimates`.
fn run_text(args: &Args) -> Result<()> {
    let Some(estimates_file) = &args.estimates else {
        bail!(
            "text two-view geometries are written from --estimates FILE; for a COLMAP \
             database, name it database.db (or give --format database) with --pairs"
        );
    };
    let mut inputs = vec![("estimates", estimates_file.as_path())];
    if let Some(p) = &args.pairs {
        inputs.push(("pair list", p.as_path()));
    }
    outputs::check("--out", &args.out, &inputs)?;
    let estimates = records::read_estimates(estimates_file).context("reading the estimates")?;
    let pairs =
        args.pairs.as_deref().map(records::read_pairs).transpose().context("reading the pairs")?;
    let (rows, failed) =
        colmap::two_view_geometries(&estimates, pairs.as_deref(), args.image_root.as_deref())
            .with_context(|| format!("reading {}", estimates_file.display()))?;
    colmap::write_two_view_geometries(&args.out, &rows)?;
    let with_f = rows.iter().filter(|r| r.f.is_some()).count();
    eprintln!(
        "{}: {} two-view geometries ({with_f} with F), {failed} failed estimates left out",
        args.out.display(),
        rows.len()
    );
    Ok(())
}

/// A COLMAP database estimated from `--pairs`.
fn run_database(args: &Args) -> Result<()> {
    if args.estimates.is_some() {
        bail!(
            "a COLMAP database needs the matches, which estimate records do not hold: give \
             --pairs without --estimates, and export-colmap estimates the pairs itself"
        );
    }
    let Some(list) = &args.pairs else {
        bail!("a COLMAP database is estimated from a pair list: give --pairs FILE");
    };
    let mut inputs = vec![("pair list", list.as_path())];
    inputs.extend(args.method.inputs());
    outputs::check("--out", &args.out, &inputs)?;
    let pairs = records::read_pairs(list).context("reading the pair list")?;
    let estimator = args.method.load(&args.model)?;
    let cancel = interrupt::cancel_on_ctrl_c()?;
    let options = PairListOptions {
        images_dir: images_dir(args.images_dir.as_deref(), list),
        control: RunControl { keep_going: args.keep_going, cache: true, cancel: cancel.clone() },
    };
    let bar = progress_bar("export-colmap", pairs.len());
    let exported = colmap_database::export_pairs(
        &estimator,
        &pairs,
        &options,
        args.image_root.as_deref(),
        &args.out,
        &|p| update(&bar, p),
    );
    bar.finish_and_clear();
    interrupt::check(&cancel)?;
    let exported = exported.context("writing the COLMAP database")?;
    let failed = report_failures(&exported.run, &pairs, args.keep_going);
    warn_about(&exported.run.records);
    if args.image_root.is_none() {
        eprintln!("images named relative to {} (--image-root)", exported.image_root.display());
    }
    let turned = &exported.turned;
    if !turned.is_empty() {
        let names: Vec<String> = turned.iter().map(|p| p.display().to_string()).collect();
        eprintln!(
            "note: {} stored with an EXIF orientation: the database holds {} upright frame, \
             which COLMAP's mapper uses as it is; COLMAP steps that read the pixels see the \
             stored frame (write the images upright first for those): {}",
            super::count(turned.len(), "image"),
            if turned.len() == 1 { "its" } else { "their" },
            names.join(", ")
        );
    }
    let s = exported.summary;
    let mut note = format!(
        "{}: {} images ({} with known intrinsics), {} pairs with matches ({} matches, {} inliers)",
        args.out.display(),
        s.images,
        s.calibrated_images,
        s.pairs,
        s.matches,
        s.inliers
    );
    let without = pairs.len() - s.pairs - s.repeated_pairs - s.same_image_pairs;
    if without > 0 {
        note += &format!("; {} without a pose from matches", super::count(without, "pair"));
    }
    if s.repeated_pairs > 0 {
        note += &format!("; {} repeated, left out", super::count(s.repeated_pairs, "pair"));
    }
    if s.same_image_pairs > 0 {
        note += &format!("; {} of one image, left out", super::count(s.same_image_pairs, "pair"));
    }
    eprintln!("{note}");
    failed.map_or(Ok(()), |f| Err(f.into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_extension_and_the_format_agree() {
        let p = Path::new;
        assert_eq!(resolve(None, p("x/database.db")).unwrap(), Format::Database);
        assert_eq!(resolve(None, p("d.SQLITE")).unwrap(), Format::Database);
        assert_eq!(resolve(None, p("g.txt")).unwrap(), Format::Text);
        assert_eq!(resolve(None, p("g.out")).unwrap(), Format::Text);
        assert_eq!(resolve(Some(Format::Database), p("g.out")).unwrap(), Format::Database);
        let err = resolve(Some(Format::Text), p("database.db")).unwrap_err();
        assert!(err.to_string().contains("name different formats"), "{err}");
    }
}
