//! `relpose infer`: the relative pose of two images, or of every pair in a pair list.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use relpose_core::estimate::{PairListOptions, run_pair_list};
use relpose_core::preprocess;
use relpose_core::records;

use super::model_args::{ModelArgs, images_dir, progress_bar, report_skipped, update};

/// Arguments of `relpose infer`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  relpose infer a.jpg b.jpg\n  relpose infer a.jpg b.jpg --json\n  \
    relpose infer --pairs pairs.json --images DIR --out estimates.csv"
)]
pub struct Args {
    /// The two images (first, second): the pose maps camera a to camera b.
    #[arg(num_args = 0..=2, value_name = "IMAGE")]
    images: Vec<PathBuf>,
    /// A pair list (JSON or CSV, docs/FORMATS.md) to run instead of two images.
    #[arg(long, value_name = "FILE", conflicts_with = "images")]
    pairs: Option<PathBuf>,
    /// Folder relative image paths of the pair list are relative to (default: the list's folder).
    #[arg(long = "images", value_name = "DIR", requires = "pairs")]
    images_dir: Option<PathBuf>,
    /// Where to write the estimate records (.csv or .json); default: JSON on stdout.
    #[arg(long, short, value_name = "FILE", requires = "pairs")]
    out: Option<PathBuf>,
    /// Print JSON instead of text (two images).
    #[arg(long)]
    json: bool,
    /// Skip unreadable images (their pairs are recorded as failed) instead of stopping.
    #[arg(long)]
    keep_going: bool,
    /// Encode both images of every pair anew instead of each distinct image once (for benchmarks).
    #[arg(long)]
    no_cache: bool,
    #[command(flatten)]
    model: ModelArgs,
}

/// Runs `relpose infer`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(list) = &args.pairs {
        return run_list(&args, list);
    }
    let [a, b] = args.images.as_slice() else {
        bail!("give two images (relpose infer a.jpg b.jpg) or a pair list (--pairs FILE)");
    };
    let started = Instant::now();
    let model = args.model.load()?;
    let (ia, ib) = rayon::join(|| preprocess::load_rgb(a), || preprocess::load_rgb(b));
    let (ia, ib) = (ia?, ib?);
    let pose = model.estimate(&ia, &ib).context("estimating the relative pose")?;
    let time_ms = started.elapsed().as_secs_f64() * 1e3;
    let (q, t) = (pose.q_wxyz(), pose.t());
    if args.json {
        let out = serde_json::json!({
            "method": args.model.method(),
            "image_a": a.display().to_string(),
            "image_b": b.display().to_string(),
            "q": q,
            "t": t,
            "rotation_angle_deg": pose.rotation_angle_deg(),
            "time_ms": time_ms,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("q (w, x, y, z): {:.6} {:.6} {:.6} {:.6}", q[0], q[1], q[2], q[3]);
        println!("t (unit):       {:.6} {:.6} {:.6}", t[0], t[1], t[2]);
        println!("rotation angle: {:.3} deg", pose.rotation_angle_deg());
    }
    Ok(())
}

fn run_list(args: &Args, list: &std::path::Path) -> anyhow::Result<()> {
    let pairs = records::read_pairs(list).context("reading the pair list")?;
    let model = args.model.load()?;
    let options = PairListOptions {
        method: args.model.method(),
        images_dir: images_dir(args.images_dir.as_deref(), list),
        keep_going: args.keep_going,
        cache: !args.no_cache,
    };
    let bar = progress_bar("infer");
    let run = run_pair_list(&model, &pairs, &options, &|p| update(&bar, p))?;
    bar.finish_and_clear();
    report_skipped(&run);
    let s = run.stats;
    eprintln!(
        "{} pairs over {} images in {:.2} s ({:.1} pairs/s; {} encoder runs; decoding {:.2} s, encoder {:.2} s, head {:.2} s)",
        pairs.len(),
        s.images_encoded,
        s.total_s,
        pairs.len() as f64 / s.total_s.max(1e-9),
        s.encoder_runs,
        s.decode_s,
        s.encode_s,
        s.head_s
    );
    match &args.out {
        Some(out) => {
            records::write_estimates(out, &run.records).context("writing the estimates")?
        }
        None => println!("{}", serde_json::to_string_pretty(&run.records)?),
    }
    Ok(())
}
