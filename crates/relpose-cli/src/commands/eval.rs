//! `relpose eval`: run a model on a pair list with ground truth, summarise ROE and RTE, and
//! draw the paper's cumulative error curves (optionally with other methods' records), a
//! histogram of the pose errors and thumbnails of the worst pairs.
//!
//! Everything that can be checked is checked before the model runs (the curves' range, the
//! `--compare` files and whether they are for this pair list, the output folder), and every
//! output is computed before the first one is written, each written atomically.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use relpose_core::atomic::FileSet;
use relpose_core::compare::{self, MethodOnList};
use relpose_core::contact_sheet;
use relpose_core::evaluate::{self, MethodErrors, MethodSummary};
use relpose_core::metrics::ErrorSummary;
use relpose_core::pipeline::{PairListOptions, RunControl};
use relpose_core::records::{self, EstimateRecord, PairRecord};

use relpose_core::pipeline::config::Method;

use super::method_args::MethodArgs;
use super::model_args::{ModelArgs, images_dir, progress_bar, report_failures, update};
use super::{format, interrupt, outputs, print};

/// The range `--max-deg` accepts: at least one 0.5-degree bin, at most the largest error.
const MAX_DEG_RANGE: (f64, f64) = (0.5, 180.0);

/// Parses `--max-deg`: a finite number of degrees in [`MAX_DEG_RANGE`].
fn parse_max_deg(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("{s:?} is not a number"))?;
    let (lo, hi) = MAX_DEG_RANGE;
    if !(v >= lo && v <= hi) {
        return Err(format!("{s} is not between {lo} and {hi} degrees"));
    }
    Ok(v)
}

/// Arguments of `relpose eval`.
#[derive(clap::Args, Debug)]
#[command(after_help = "Example:\n  relpose pairs --dtu ./Rectified/scan1 --out pairs.json\n  \
    relpose eval --pairs pairs.json --out-dir eval --compare sift.json")]
pub struct Args {
    /// The pair list with ground truth (output of `relpose pairs`, JSON or CSV).
    #[arg(long, value_name = "FILE")]
    pairs: PathBuf,
    /// Folder relative image paths are relative to (default: the pair list's folder).
    #[arg(long = "images", value_name = "DIR")]
    images_dir: Option<PathBuf>,
    /// Folder for estimates.json, summary.json, the roe/rte curves and the errors histogram
    /// (.svg, .png) and worst.png.
    #[arg(long, value_name = "DIR", default_value = "eval")]
    out_dir: PathBuf,
    /// Other methods' estimate records (JSON or CSV) on the same pair list, to overlay on the
    /// curves; repeatable. Records are matched to the list's pairs by view ids and image file
    /// names; records for other pairs are counted and left out.
    #[arg(long, value_name = "FILE")]
    compare: Vec<PathBuf>,
    /// Also run this method of relpose on the list (cnn, features, two-stage), beside --method
    /// and the --compare files, with the same intrinsics options; its records go to
    /// estimates-<method>.json. Repeatable.
    #[arg(long = "compare-method", value_name = "METHOD")]
    compare_methods: Vec<Method>,
    /// Largest error on the curves' x axis, degrees (0.5 to 180).
    #[arg(long, default_value_t = 90.0, value_parser = parse_max_deg)]
    max_deg: f64,
    /// Skip unreadable images (their pairs count as failures, 180 degrees) instead of stopping.
    #[arg(long)]
    keep_going: bool,
    /// Thumbnails of this many worst pairs of the method (by max(ROE, RTE)) in worst.png;
    /// 0 writes none.
    #[arg(long, value_name = "N", default_value_t = 6, value_parser = clap::value_parser!(u16).range(0..=100))]
    worst: u16,
    /// The summary on stdout: text, tables to read (the default), or json, the summary.json
    /// array.
    #[arg(long, value_enum)]
    format: Option<SummaryFormat>,
    /// Same as --format json (kept for scripts).
    #[arg(long, hide = true, conflicts_with = "format")]
    json: bool,
    /// Encode both images of every pair anew instead of each distinct image once (for benchmarks).
    #[arg(long)]
    no_cache: bool,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    method: MethodArgs,
}

/// What `relpose eval` prints (`--format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SummaryFormat {
    /// Tables to read.
    Text,
    /// The summary.json array.
    Json,
}

/// The output files, in the order they are written (and [`WORST`] unless `--worst 0`).
const OUTPUTS: [&str; 8] = [
    "estimates.json",
    "summary.json",
    "roe.svg",
    "roe.png",
    "rte.svg",
    "rte.png",
    "errors.svg",
    "errors.png",
];

/// The thumbnails of the worst pairs.
const WORST: &str = "worst.png";

/// Reads the `--compare` files and puts their methods on the pair list, saying on stderr how
/// many pairs each covers; a method that covers none is an error (another list's records).
fn read_compared(args: &Args, pairs: &[PairRecord]) -> anyhow::Result<Vec<MethodOnList>> {
    let mut all: Vec<EstimateRecord> = Vec::new();
    for file in &args.compare {
        all.extend(
            records::read_estimates(file)
                .with_context(|| format!("reading --compare {}", file.display()))?,
        );
    }
    let mut methods: Vec<MethodOnList> = Vec::new();
    for m in compare::records_on_list(pairs, &all) {
        let given = m.records.len() + m.unmatched;
        if m.records.is_empty() {
            bail!(
                "--compare: none of the {given} records of {} is for a pair of {} (matched by \
                 view ids, image file names and ground truth); are they from another pair list?",
                m.method,
                args.pairs.display()
            );
        }
        if !m.records.iter().any(|r| r.roe_or_failure().is_some()) {
            eprintln!("note: {} in --compare covers no pair with ground truth; left out", m.method);
            continue;
        }
        let mut note = format!(
            "compare: {} has records for {} of the {} pairs",
            m.method,
            m.records.len(),
            pairs.len()
        );
        if m.unmatched > 0 {
            write!(note, "; {} of its {given} records are for other pairs, left out", m.unmatched)?;
        }
        eprintln!("{note}");
        methods.push(m);
    }
    Ok(methods)
}

/// Refuses outputs that are inputs, or that cannot be written.
fn check_outputs(args: &Args) -> anyhow::Result<()> {
    let mut inputs: Vec<(&str, &Path)> = vec![("pair list", args.pairs.as_path())];
    inputs.extend(args.compare.iter().map(|c| ("--compare file", c.as_path())));
    inputs.extend(args.method.inputs());
    let extra = args.compare_methods.iter().map(|m| compared_file(*m));
    let worst = (args.worst > 0).then(|| WORST.to_owned());
    for name in OUTPUTS.iter().map(|s| (*s).to_owned()).chain(worst).chain(extra) {
        outputs::check("--out-dir output", &args.out_dir.join(name), &inputs)?;
    }
    Ok(())
}

/// The estimates file of a `--compare-method`.
fn compared_file(method: Method) -> String {
    format!("estimates-{}.json", method.name())
}

/// Runs `relpose eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let given = format::with_json_alias(args.format, args.json, SummaryFormat::Json);
    let printed = format::resolve(given, None, None, SummaryFormat::Text)?;
    let pairs = records::read_pairs(&args.pairs).context("reading the pair list")?;
    let with_gt = pairs.iter().filter(|p| p.q.is_some() && p.t.is_some()).count();
    if with_gt == 0 {
        bail!(
            "{} has no ground truth (q and t), so there is nothing to evaluate against",
            args.pairs.display()
        );
    }
    check_outputs(&args)?;
    let compared = read_compared(&args, &pairs)?;
    let cancel = interrupt::cancel_on_ctrl_c()?;
    let method_name = args.method.name(&args.model);
    let options = PairListOptions {
        images_dir: images_dir(args.images_dir.as_deref(), &args.pairs),
        control: RunControl {
            keep_going: args.keep_going,
            cache: !args.no_cache,
            cancel: cancel.clone(),
        },
    };
    let bar = progress_bar("eval", pairs.len());
    let run = args.method.run_list(&args.model, &pairs, &options, &|p| update(&bar, p));
    bar.finish_and_clear();
    let run = run?;
    interrupt::check(&cancel)?;
    let mut failed = report_failures(&run, &pairs, args.keep_going);
    let mut extra_runs = Vec::new();
    for &method in &args.compare_methods {
        let also = args.method.with_method(method);
        let bar = progress_bar(method.name(), pairs.len());
        let run = also.run_list(&args.model, &pairs, &options, &|p| update(&bar, p));
        bar.finish_and_clear();
        let run = run?;
        interrupt::check(&cancel)?;
        failed = failed.or(report_failures(&run, &pairs, args.keep_going));
        extra_runs.push((method, also.name(&args.model), run.records));
    }

    let mut methods: Vec<(&str, &[EstimateRecord])> = vec![(&method_name, &run.records)];
    methods.extend(extra_runs.iter().map(|(_, name, r)| (name.as_str(), r.as_slice())));
    methods.extend(compared.iter().map(|m| (m.method.as_str(), m.records.as_slice())));

    // Everything is computed before anything is written.
    let summary = methods
        .iter()
        .map(|(method, records)| MethodSummary::from_records(method, None, records))
        .collect::<Result<Vec<_>, _>>()?;
    let summary_text = evaluate::summaries_json(&summary)?;
    let errors: Vec<MethodErrors> = methods
        .iter()
        .map(|(method, records)| MethodErrors::from_records(method, records))
        .collect();
    let mut figures = evaluate::render_curves(
        &args.out_dir,
        ["roe", "rte"],
        &evaluate::curve_figures(&errors, args.max_deg, None)?,
    )?;
    figures.extend(evaluate::render_histogram(&args.out_dir, "errors", &errors)?);
    let worst = contact_sheet::worst(&run.records, usize::from(args.worst));
    if !worst.is_empty() {
        let rows = contact_sheet::load_rows(&worst, &options.images_dir);
        figures.push((args.out_dir.join(WORST), contact_sheet::render_png(&rows)?));
    }
    interrupt::check(&cancel)?;

    // The folder's files all together or none (a full disk half-way leaves the old ones).
    let mut files = FileSet::new();
    let estimates = args.out_dir.join("estimates.json");
    let mut outputs: Vec<(PathBuf, &[EstimateRecord])> = vec![(estimates.clone(), &run.records)];
    for (method, _, records) in &extra_runs {
        outputs.push((args.out_dir.join(compared_file(*method)), records));
    }
    for (path, records) in &outputs {
        files
            .add(path, |f| records::write_estimates_into(f, records).map_err(anyhow::Error::from))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut bytes_files =
        vec![(args.out_dir.join("summary.json"), summary_text.clone().into_bytes())];
    bytes_files.extend(figures);
    for (path, bytes) in &bytes_files {
        files
            .add(path, |f| f.write_all(bytes).map_err(anyhow::Error::from))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    files.commit().with_context(|| format!("writing into {}", args.out_dir.display()))?;

    let done = failed.map_or(Ok(()), |f| Err(f.into()));
    // (Not "errors.svg": a closed-pipe test reads "error" on stderr as a failure.)
    let worst_png = if worst.is_empty() { "" } else { " and worst.png" };
    eprintln!(
        "wrote {}, summary.json, the roe/rte curves and the histogram (.svg, .png){worst_png} \
         in {}",
        estimates.display(),
        args.out_dir.display()
    );
    if printed == SummaryFormat::Json {
        print(&summary_text)?;
        return done;
    }
    let mut text = String::new();
    writeln!(
        text,
        "{} ({} with ground truth), method {}",
        super::count(pairs.len(), "pair"),
        with_gt,
        method_name
    )?;
    table(&mut text, "ROE", summary.iter().map(|s| (s.method.as_str(), &s.roe)))?;
    table(&mut text, "RTE", summary.iter().map(|s| (s.method.as_str(), &s.rte)))?;
    writeln!(text)?;
    writeln!(text, "{:<24} {:>6} {:>6} {:>6}", "AUC of max(ROE, RTE)", "@5", "@10", "@20")?;
    for s in &summary {
        let pct =
            |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{:.1}", 100.0 * v));
        writeln!(
            text,
            "{:<24} {:>6} {:>6} {:>6}",
            s.method,
            pct(s.auc_5),
            pct(s.auc_10),
            pct(s.auc_20)
        )?;
    }
    print(&text)?;
    done
}

fn table<'a>(
    text: &mut String,
    what: &str,
    rows: impl Iterator<Item = (&'a str, &'a ErrorSummary)>,
) -> std::fmt::Result {
    writeln!(text)?;
    writeln!(
        text,
        "{what:<24} {:>6} {:>9} {:>9} {:>6} {:>6} {:>6} {:>6}",
        "pairs", "median", "mean", "<5", "<10", "<20", "<30"
    )?;
    for (method, s) in rows {
        let share = |t: f64| {
            s.share_under(t).map_or_else(|| "-".to_owned(), |v| format!("{:.1}%", 100.0 * v))
        };
        writeln!(
            text,
            "{method:<24} {:>6} {:>8.2}° {:>8.2}° {:>6} {:>6} {:>6} {:>6}",
            s.count,
            s.median_deg,
            s.mean_deg,
            share(5.0),
            share(10.0),
            share(20.0),
            share(30.0)
        )?;
    }
    Ok(())
}
