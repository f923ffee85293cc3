//! `relpose eval`: run a model on a pair list with ground truth, summarise ROE and RTE, and
//! draw the paper's cumulative error curves (optionally with other methods' records).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use relpose_core::estimate::{PairListOptions, run_pair_list};
use relpose_core::metrics::ErrorSummary;
use relpose_core::plot::{self, CumulativePlot, Curve};
use relpose_core::records::{self, EstimateRecord};

use super::model_args::{ModelArgs, images_dir, progress_bar, report_skipped, update};

/// Arguments of `relpose eval`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Example:\n  relpose pairs --dataset dtu ... --out pairs.json\n  \
    relpose eval --pairs pairs.json --out-dir eval --compare sift.json")]
pub struct Args {
    /// The pair list with ground truth (output of `relpose pairs`, JSON or CSV).
    #[arg(long, value_name = "FILE")]
    pairs: PathBuf,
    /// Folder relative image paths are relative to (default: the pair list's folder).
    #[arg(long = "images", value_name = "DIR")]
    images_dir: Option<PathBuf>,
    /// Folder for estimates.json, summary.json and the roe/rte curves (.svg, .png).
    #[arg(long, value_name = "DIR", default_value = "eval")]
    out_dir: PathBuf,
    /// Other methods' estimate records (JSON or CSV) to overlay on the curves; repeatable.
    #[arg(long, value_name = "FILE")]
    compare: Vec<PathBuf>,
    /// Largest error on the curves' x axis, degrees.
    #[arg(long, default_value_t = 90.0)]
    max_deg: f64,
    /// Skip unreadable images (their pairs count as failures, 180 degrees) instead of stopping.
    #[arg(long)]
    keep_going: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Encode both images of every pair anew instead of each distinct image once (for benchmarks).
    #[arg(long)]
    no_cache: bool,
    #[command(flatten)]
    model: ModelArgs,
}

/// One method's errors and their summaries.
struct MethodErrors {
    method: String,
    roe: Vec<f64>,
    rte: Vec<f64>,
}

impl MethodErrors {
    fn from_records(method: &str, records: &[&EstimateRecord]) -> Self {
        let roe = records.iter().filter_map(|r| r.roe_or_failure()).collect();
        let rte = records.iter().filter_map(|r| r.rte_or_failure()).collect();
        Self { method: method.to_owned(), roe, rte }
    }
}

/// Runs `relpose eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let pairs = records::read_pairs(&args.pairs).context("reading the pair list")?;
    let with_gt = pairs.iter().filter(|p| p.q.is_some() && p.t.is_some()).count();
    if with_gt == 0 {
        bail!(
            "{} has no ground truth (q and t), so there is nothing to evaluate against",
            args.pairs.display()
        );
    }
    let model = args.model.load()?;
    let options = PairListOptions {
        method: args.model.method(),
        images_dir: images_dir(args.images_dir.as_deref(), &args.pairs),
        keep_going: args.keep_going,
        cache: !args.no_cache,
    };
    let bar = progress_bar("eval");
    let run = run_pair_list(&model, &pairs, &options, &|p| update(&bar, p))?;
    bar.finish_and_clear();
    report_skipped(&run);

    let ours: Vec<&EstimateRecord> = run.records.iter().collect();
    let mut methods = vec![MethodErrors::from_records(&options.method, &ours)];
    let mut compared: Vec<EstimateRecord> = Vec::new();
    for file in &args.compare {
        compared.extend(
            records::read_estimates(file)
                .with_context(|| format!("reading --compare {}", file.display()))?,
        );
    }
    let mut names: Vec<String> = Vec::new();
    for r in &compared {
        if !names.contains(&r.method) {
            names.push(r.method.clone());
        }
    }
    for name in names {
        let recs: Vec<&EstimateRecord> = compared.iter().filter(|r| r.method == name).collect();
        let m = MethodErrors::from_records(&name, &recs);
        if m.roe.is_empty() {
            eprintln!("note: {name} in --compare has no ground-truth errors; left out");
            continue;
        }
        methods.push(m);
    }

    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    let estimates = args.out_dir.join("estimates.json");
    records::write_estimates(&estimates, &run.records).context("writing the estimates")?;

    let mut summary = Vec::new();
    for m in &methods {
        let roe = ErrorSummary::from_errors(&m.roe)
            .with_context(|| format!("summarising the ROE of {}", m.method))?;
        let rte = ErrorSummary::from_errors(&m.rte)
            .with_context(|| format!("summarising the RTE of {}", m.method))?;
        summary.push((m.method.clone(), roe, rte));
    }
    let summary_json: Vec<serde_json::Value> = summary
        .iter()
        .map(|(method, roe, rte)| serde_json::json!({"method": method, "roe": roe, "rte": rte}))
        .collect();
    std::fs::write(
        args.out_dir.join("summary.json"),
        serde_json::to_string_pretty(&summary_json)? + "\n",
    )
    .context("writing summary.json")?;
    for (name, title, axis, pick) in [
        ("roe", "Rotation error (ROE)", "ROE (degrees)", 0usize),
        ("rte", "Translation direction error (RTE)", "RTE (degrees)", 1),
    ] {
        let curves = methods
            .iter()
            .map(|m| {
                Curve::from_errors(&m.method, if pick == 0 { &m.roe } else { &m.rte }, args.max_deg)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let figure = CumulativePlot {
            title: title.into(),
            x_label: axis.into(),
            max_deg: args.max_deg,
            curves,
        };
        write_figure(&figure, &args.out_dir, name)?;
    }

    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary_json)?);
    } else {
        println!(
            "{} pairs ({} with ground truth), model {}",
            pairs.len(),
            with_gt,
            model.info().source
        );
        print_table("ROE", summary.iter().map(|(m, roe, _)| (m.as_str(), roe)));
        print_table("RTE", summary.iter().map(|(m, _, rte)| (m.as_str(), rte)));
        println!(
            "wrote {} and roe/rte .svg/.png in {}",
            estimates.display(),
            args.out_dir.display()
        );
    }
    Ok(())
}

fn write_figure(figure: &CumulativePlot, dir: &Path, name: &str) -> anyhow::Result<()> {
    plot::write_svg(figure, &dir.join(format!("{name}.svg")))?;
    plot::write_png(figure, &dir.join(format!("{name}.png")))?;
    Ok(())
}

fn print_table<'a>(what: &str, rows: impl Iterator<Item = (&'a str, &'a ErrorSummary)>) {
    println!();
    println!(
        "{what:<24} {:>6} {:>9} {:>9} {:>6} {:>6} {:>6} {:>6}",
        "pairs", "median", "mean", "<5", "<10", "<20", "<30"
    );
    for (method, s) in rows {
        let share = |t: f64| {
            s.share_under(t).map_or_else(|| "-".to_owned(), |v| format!("{:.1}%", 100.0 * v))
        };
        println!(
            "{method:<24} {:>6} {:>8.2}° {:>8.2}° {:>6} {:>6} {:>6} {:>6}",
            s.count,
            s.median_deg,
            s.mean_deg,
            share(5.0),
            share(10.0),
            share(20.0),
            share(30.0)
        );
    }
}
