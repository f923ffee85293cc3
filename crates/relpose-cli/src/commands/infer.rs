//! `relpose infer`: the relative pose of two images, or of every pair in a pair list.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use relpose_core::pipeline::{PairListOptions, RunControl, resolve_image};
use relpose_core::preprocess;
use relpose_core::records::{self, PairRecord};

use super::method_args::{MethodArgs, parse_intrinsics};
use super::model_args::{ModelArgs, images_dir, progress_bar, report_failures, update};
use super::{format, interrupt, outputs, print};

/// What `relpose infer` prints or writes (`--format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Text to read: the pose of two images, a table of a pair list's estimates.
    Text,
    /// JSON.
    Json,
    /// CSV, one row a record.
    Csv,
    /// Parquet, the CSV's columns.
    Parquet,
}

impl Format {
    /// The records format, `None` for text.
    fn records(self) -> Option<records::Format> {
        match self {
            Self::Text => None,
            Self::Json => Some(records::Format::Json),
            Self::Csv => Some(records::Format::Csv),
            Self::Parquet => Some(records::Format::Parquet),
        }
    }

    /// The format `--out`'s extension names (JSON without one), `None` for an extension
    /// that names none.
    fn of_out(out: Option<&Path>) -> Option<Self> {
        match records::Format::for_output(out?).ok()? {
            records::Format::Csv => Some(Self::Csv),
            records::Format::Parquet => Some(Self::Parquet),
            _ => Some(Self::Json),
        }
    }
}

/// Arguments of `relpose infer`.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Examples:\n  relpose infer a.jpg b.jpg\n  relpose infer a.jpg b.jpg --format json\n  \
    relpose infer a.jpg b.jpg --out estimate.json\n  \
    relpose infer --pairs pairs.json --images DIR --out estimates.csv"
)]
pub struct Args {
    /// The two images (first, second): the pose maps camera a to camera b.
    #[arg(num_args = 0..=2, value_name = "IMAGE")]
    images: Vec<PathBuf>,
    /// A pair list (JSON, CSV, Parquet or an hloc pairs.txt, docs/FORMATS.md) to run instead of
    /// two images.
    // Not `conflicts_with = "images"`: clap then lets `requires = "pairs"` pass whenever the
    // images are given (clap-rs/clap#4520); the conflict is checked in `run`.
    #[arg(help_heading = "Input", long, value_name = "FILE")]
    pairs: Option<PathBuf>,
    /// Folder relative image paths of the pair list are relative to (default: the list's folder).
    #[arg(help_heading = "Input", long = "images", value_name = "DIR", requires = "pairs")]
    images_dir: Option<PathBuf>,
    /// Where to write the estimate records (.json, .csv or .parquet, written whole or not at
    /// all) instead of standard output (--pairs); with two images the record is written in
    /// addition to the printed pose.
    #[arg(help_heading = "Output", long, short, value_name = "FILE")]
    out: Option<PathBuf>,
    /// What is printed or written. With --pairs: the records as json (the default, or the
    /// format --out's extension names), csv or parquet, or text, a table one line a pair
    /// (stdout only). With two images: text (the default), the pose; json, the pose and the
    /// record's fields; csv or parquet, the record. An --out extension naming another format
    /// is an error.
    #[arg(help_heading = "Output", long, value_enum)]
    format: Option<Format>,
    /// Same as --format json (kept for scripts).
    #[arg(help_heading = "Output", long, hide = true, conflicts_with = "format")]
    json: bool,
    /// Draw the two images side by side with the inlier matches (coloured by score, red to
    /// green), a few epipolar lines and the pose, into a PNG file (two images).
    #[arg(help_heading = "Output", long, value_name = "FILE.png", conflicts_with = "pairs")]
    draw: Option<PathBuf>,
    /// Skip unreadable images (their pairs are recorded as failed) instead of stopping.
    #[arg(help_heading = "Pair lists", long, requires = "pairs")]
    keep_going: bool,
    /// Encode both images of every pair anew instead of each distinct image once (for benchmarks).
    #[arg(help_heading = "Pair lists", long, requires = "pairs")]
    no_cache: bool,
    /// Intrinsics of the first image (two images): fx,fy,cx,cy, pixels of the stored image.
    #[arg(help_heading = "Intrinsics", long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics, conflicts_with = "pairs")]
    intrinsics_a: Option<[f64; 4]>,
    /// Intrinsics of the second image (two images): fx,fy,cx,cy.
    #[arg(help_heading = "Intrinsics", long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics, conflicts_with = "pairs")]
    intrinsics_b: Option<[f64; 4]>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    method: MethodArgs,
}

/// Runs `relpose infer`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.pairs.is_some() && !args.images.is_empty() {
        use clap::CommandFactory as _;
        let (kind, message) = (
            clap::error::ErrorKind::ArgumentConflict,
            "the argument '--pairs <FILE>' cannot be used with '[IMAGE]...'",
        );
        let mut cli = crate::Cli::command();
        cli.build();
        match cli.find_subcommand_mut("infer") {
            Some(infer) => infer.error(kind, message).exit(),
            None => cli.error(kind, message).exit(),
        }
    }
    if let Some(list) = &args.pairs {
        return run_list(&args, list);
    }
    let [a, b] = args.images.as_slice() else {
        bail!("give two images (relpose infer a.jpg b.jpg) or a pair list (--pairs FILE)");
    };
    // Text is what is printed; a records format given must agree with --out's extension.
    let printed = match format::with_json_alias(args.format, args.json, Format::Json) {
        None | Some(Format::Text) => Format::Text,
        Some(f) => {
            format::resolve(Some(f), args.out.as_deref(), Format::of_out(args.out.as_deref()), f)?
        }
    };
    let mut inputs = vec![("first image", a.as_path()), ("second image", b.as_path())];
    inputs.extend(args.method.inputs());
    if let Some(out) = &args.out {
        outputs::check_records("--out", out, &inputs)?;
    }
    if let Some(draw) = &args.draw {
        relpose_core::draw::check_path(draw)?;
        if let Some(out) = &args.out {
            inputs.push(("--out", out.as_path()));
        }
        outputs::check("--draw", draw, &inputs)?;
    }
    let (ia, ib) = rayon::join(|| preprocess::load_rgb(a), || preprocess::load_rgb(b));
    let (ia, ib) = (ia?, ib?);
    let pair = PairRecord {
        image_a: Some(a.display().to_string()),
        image_b: Some(b.display().to_string()),
        ..PairRecord::default()
    };
    let estimate = args.method.run_two(
        &args.model,
        &pair,
        [(&ia, a.as_path(), args.intrinsics_a), (&ib, b.as_path(), args.intrinsics_b)],
    )?;
    let record = &estimate.record;
    if let Some(out) = &args.out {
        records::write_estimates(out, std::slice::from_ref(record))
            .context("writing the estimate")?;
    }
    if let Some(draw) = &args.draw {
        let options = relpose_core::draw::DrawOptions::default();
        relpose_core::draw::write_png(draw, &ia, &ib, &estimate, &options)?;
    }
    let Some(pose) = estimate.pose else {
        bail!(
            "{} found no pose: {} inliers among the matches (try --method two-stage, or give --intrinsics)",
            record.method,
            record.inliers.unwrap_or(0)
        );
    };
    let (method, time_ms) = (record.method.clone(), record.time_ms);
    let (q, t) = (pose.q_wxyz(), pose.t());
    if let Some(records_format) = printed.records().filter(|f| *f != records::Format::Json) {
        return format::write_estimates(None, std::slice::from_ref(record), records_format);
    }
    let mut text = String::new();
    if printed == Format::Json {
        let out = serde_json::json!({
            "method": method,
            "image_a": a.display().to_string(),
            "image_b": b.display().to_string(),
            "q": q,
            "t": t,
            "rotation_angle_deg": pose.rotation_angle_deg(),
            "time_ms": time_ms,
        });
        let mut out = out;
        for (key, value) in [
            ("source", serde_json::json!(record.source)),
            ("confidence", serde_json::json!(record.confidence)),
            ("intrinsics", serde_json::json!(record.intrinsics)),
            ("k_a", serde_json::json!(record.k_a)),
            ("k_b", serde_json::json!(record.k_b)),
            ("degeneracy", serde_json::json!(record.degeneracy)),
            ("inliers", serde_json::json!(record.inliers)),
            ("matches", serde_json::json!(record.matches)),
            ("match_score", serde_json::json!(record.match_score)),
            ("cnn_deg", serde_json::json!(record.cnn_deg)),
            ("parallax_deg", serde_json::json!(record.parallax_deg)),
            ("rotation_sigma_deg", serde_json::json!(record.rotation_sigma_deg)),
            ("translation_sigma_deg", serde_json::json!(record.translation_sigma_deg)),
        ] {
            if !value.is_null() {
                out[key] = value;
            }
        }
        text = serde_json::to_string_pretty(&out)? + "\n";
    } else {
        writeln!(text, "q (w, x, y, z): {:.6} {:.6} {:.6} {:.6}", q[0], q[1], q[2], q[3])?;
        writeln!(text, "t (unit):       {:.6} {:.6} {:.6}", t[0], t[1], t[2])?;
        writeln!(text, "rotation angle: {:.3} deg", pose.rotation_angle_deg())?;
        if let (Some(source), Some(c)) = (&record.source, record.confidence) {
            let k = record.intrinsics.as_deref().unwrap_or("none");
            let n = record.inliers.unwrap_or(0);
            writeln!(
                text,
                "source:         {source} ({n} inliers, confidence {c:.2}, intrinsics {k})"
            )?;
        } else if let Some(c) = record.confidence {
            writeln!(text, "confidence:     {c:.2}")?;
        }
        if let Some(d) = record.degeneracy.as_deref().filter(|d| *d != "none") {
            writeln!(text, "degeneracy:     {d}")?;
        }
    }
    print(&text)
}

/// Refuses an `--out` that is the pair list or one of its images, or that cannot be written,
/// or (without a `--format`) whose extension names no records format.
fn check_out(
    out: &Path,
    list: &Path,
    extra: &[(&'static str, &Path)],
    pairs: &[PairRecord],
    dir: &Path,
    format_given: bool,
) -> anyhow::Result<()> {
    let mut inputs: Vec<(&str, PathBuf)> = vec![("pair list", list.to_path_buf())];
    inputs.extend(extra.iter().map(|(w, p)| (*w, p.to_path_buf())));
    if out.exists() {
        for p in pairs {
            for image in [&p.image_a, &p.image_b].into_iter().flatten() {
                inputs.push(("image", resolve_image(dir, image)));
            }
        }
    }
    let inputs: Vec<(&str, &Path)> = inputs.iter().map(|(w, p)| (*w, p.as_path())).collect();
    if format_given {
        outputs::check("--out", out, &inputs)
    } else {
        outputs::check_records("--out", out, &inputs)
    }
}

/// The estimates as a table to read, one line a pair: images, q, t, source, confidence,
/// inliers ("-" where a record has none; "no pose" for a failure).
fn table(estimates: &[records::EstimateRecord]) -> String {
    let dash = || "-".to_owned();
    let numbers = |v: &[f64]| v.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(" ");
    let mut rows = vec![
        ["image_a", "image_b", "q (w x y z)", "t", "source", "confidence", "inliers"]
            .map(str::to_owned),
    ];
    for r in estimates {
        let (q, t) = match (r.q, r.t) {
            (Some(q), Some(t)) => (numbers(&q), numbers(&t)),
            _ => ("no pose".to_owned(), dash()),
        };
        rows.push([
            r.image_a.clone().or_else(|| r.id_a.clone()).unwrap_or_else(dash),
            r.image_b.clone().or_else(|| r.id_b.clone()).unwrap_or_else(dash),
            q,
            t,
            r.source.clone().unwrap_or_else(dash),
            r.confidence.map_or_else(dash, |c| format!("{c:.2}")),
            r.inliers.map_or_else(dash, |n| n.to_string()),
        ]);
    }
    let mut widths = [0; 7];
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let mut text = String::new();
    for row in &rows {
        let cells: Vec<String> =
            row.iter().zip(widths).map(|(cell, w)| format!("{cell:<w$}")).collect();
        text += cells.join("  ").trim_end();
        text.push('\n');
    }
    text
}

fn run_list(args: &Args, list: &Path) -> anyhow::Result<()> {
    let out = args.out.as_deref();
    let given = format::with_json_alias(args.format, args.json, Format::Json);
    let chosen = format::resolve(given, out, Format::of_out(out), Format::Json)?;
    if let (Format::Text, Some(out)) = (chosen, out) {
        bail!(
            "--format text prints a table to read; --out {} writes records (.json, .csv or \
             .parquet): give one of them",
            out.display()
        );
    }
    let pairs = records::read_pairs(list).context("reading the pair list")?;
    let dir = images_dir(args.images_dir.as_deref(), list);
    if let Some(out) = out {
        check_out(out, list, &args.method.inputs(), &pairs, &dir, given.is_some())?;
    }
    let cancel = interrupt::cancel_on_ctrl_c()?;
    let options = PairListOptions {
        images_dir: dir,
        control: RunControl {
            keep_going: args.keep_going,
            cache: !args.no_cache,
            cancel: cancel.clone(),
        },
    };
    let bar = progress_bar("infer", pairs.len());
    let run = args.method.run_list(&args.model, &pairs, &options, &|p| update(&bar, p));
    bar.finish_and_clear();
    let run = run?;
    interrupt::check(&cancel)?;
    let failed = report_failures(&run, &pairs, args.keep_going);
    let s = run.stats;
    if args.method.method != relpose_core::pipeline::config::Method::Cnn {
        eprintln!(
            "{} in {:.2} s ({:.1} pairs/s; {}, features computed once per image)",
            super::count(pairs.len(), "pair"),
            s.total_s,
            pairs.len() as f64 / s.total_s.max(1e-9),
            args.method.name(&args.model)
        );
    } else {
        eprintln!(
            "{} over {} in {:.2} s ({:.1} pairs/s; {} encoder runs; decoding {:.2} s, encoder {:.2} s, head {:.2} s)",
            super::count(pairs.len(), "pair"),
            super::count(s.images_encoded, "image"),
            s.total_s,
            pairs.len() as f64 / s.total_s.max(1e-9),
            s.encoder_runs,
            s.decode_s,
            s.encode_s,
            s.head_s
        );
    }
    match chosen.records() {
        Some(f) => {
            format::write_estimates(out, &run.records, f).context("writing the estimates")?
        }
        None => print(&table(&run.records))?,
    }
    failed.map_or(Ok(()), |f| Err(f.into()))
}
