//! `relpose export-colmap`: estimated relative poses as COLMAP two-view geometries (text).

use std::path::PathBuf;

use anyhow::{Context, Result};
use relpose_core::export::colmap;
use relpose_core::records;

/// Arguments of `relpose export-colmap`.
#[derive(clap::Args)]
pub struct Args {
    /// Estimate records (`relpose infer --pairs`, `relpose eval`, the baselines), JSON or CSV.
    #[arg(long, value_name = "FILE")]
    estimates: PathBuf,
    /// The pair list the estimates are for: its intrinsics give each pair's F (without it, F
    /// is written as nan).
    #[arg(long, value_name = "FILE")]
    pairs: Option<PathBuf>,
    /// COLMAP's image folder: images are named relative to it (default: by file name).
    #[arg(long, value_name = "DIR")]
    image_root: Option<PathBuf>,
    /// The text file to write (format: docs/FORMATS.md, "COLMAP two-view geometries").
    #[arg(long, short)]
    out: PathBuf,
}

/// Runs `relpose export-colmap`.
pub fn run(args: Args) -> Result<()> {
    let mut inputs = vec![("estimates", args.estimates.as_path())];
    if let Some(p) = &args.pairs {
        inputs.push(("pair list", p.as_path()));
    }
    super::outputs::check("--out", &args.out, &inputs)?;
    let estimates = records::read_estimates(&args.estimates).context("reading the estimates")?;
    let pairs =
        args.pairs.as_deref().map(records::read_pairs).transpose().context("reading the pairs")?;
    let (rows, failed) =
        colmap::two_view_geometries(&estimates, pairs.as_deref(), args.image_root.as_deref())
            .with_context(|| format!("reading {}", args.estimates.display()))?;
    colmap::write_two_view_geometries(&args.out, &rows)?;
    let with_f = rows.iter().filter(|r| r.f.is_some()).count();
    eprintln!(
        "{}: {} two-view geometries ({with_f} with F), {failed} failed estimates left out",
        args.out.display(),
        rows.len()
    );
    Ok(())
}
