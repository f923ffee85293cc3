//! Arguments shared by `relpose infer` and `relpose eval`: which model, how to run it.

use std::path::{Path, PathBuf};

use anyhow::Context;
use relpose_core::model::{
    MAX_BATCH_SIZE, MAX_THREADS, Model, ModelOptions, check_batch_size, check_threads,
};
use relpose_core::source::Progress;

/// Model selection and runtime options.
#[derive(clap::Args, Debug)]
pub struct ModelArgs {
    /// Model folder (encoder.onnx + head.onnx); default: the model embedded in relpose.
    #[arg(help_heading = "Model and runtime", long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// ONNX Runtime library file or folder (default: ORT_DYLIB_PATH, the onnxruntime Python package, system paths).
    #[arg(help_heading = "Model and runtime", long, value_name = "PATH")]
    pub runtime: Option<PathBuf>,
    /// Threads ONNX Runtime uses, 1-256 (default: all cores).
    #[arg(help_heading = "Model and runtime", long, value_parser = parse_threads, allow_negative_numbers = true)]
    pub threads: Option<usize>,
    /// Images per encoder run, 1-1024.
    #[arg(help_heading = "Model and runtime", long, default_value_t = 16, value_parser = parse_batch, allow_negative_numbers = true)]
    pub batch: usize,
}

/// `s` as a whole number that `check` accepts, else a message naming the range 1 to `max`.
fn whole_number(
    s: &str,
    max: usize,
    check: impl Fn(i128) -> Option<usize>,
) -> Result<usize, String> {
    s.trim()
        .parse::<i128>()
        .ok()
        .and_then(check)
        .ok_or_else(|| format!("must be a whole number from 1 to {max}, got '{s}'"))
}

fn parse_batch(s: &str) -> Result<usize, String> {
    whole_number(s, MAX_BATCH_SIZE, |n| check_batch_size(n).ok())
}

fn parse_threads(s: &str) -> Result<usize, String> {
    whole_number(s, MAX_THREADS, |n| check_threads(i64::try_from(n).ok()?).ok())
}

impl ModelArgs {
    /// How the networks are loaded and run: --runtime, --threads, --batch, and the host's
    /// runtime library when relpose runs inside Python.
    pub fn runtime_options(&self) -> ModelOptions {
        let mut options = ModelOptions::default().with_batch_size(self.batch);
        if let Some(t) = self.threads {
            options = options.with_threads(t);
        }
        if let Some(r) = &self.runtime {
            options = options.with_runtime_library(r);
        }
        if let Some(host) = crate::host_runtime_library() {
            options = options.with_host_runtime_library(host);
        }
        options
    }

    /// Loads the CNN alone (`relpose pairs --retrieval`'s embeddings).
    pub fn load(&self) -> anyhow::Result<Model> {
        let options = self.runtime_options();
        match &self.model {
            Some(dir) => Model::load(dir, &options)
                .with_context(|| format!("loading model {}", dir.display())),
            None => Model::embedded_default(&options).context("loading the embedded default model"),
        }
    }

    /// The method name for the records: `cnn:default` or `cnn:<folder name>`.
    pub fn method(&self) -> String {
        relpose_core::pipeline::config::cnn_name(self.model.as_deref())
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(message: &str, pairs: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    // the run's steps are its distinct images and its pairs: the bar shows a share, not steps
    let style =
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {percent:>3}% (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(format!("{message}: {}", super::count(pairs, "pair")));
    bar
}

/// Updates `bar` from a run's progress.
pub fn update(bar: &indicatif::ProgressBar, p: Progress) {
    bar.set_length(p.total as u64);
    bar.set_position(p.done as u64);
}

/// The folder relative image paths are resolved against: `--images`, else the list's folder.
pub fn images_dir(images: Option<&Path>, list: &Path) -> PathBuf {
    match images {
        Some(d) => d.to_path_buf(),
        None => list.parent().map(Path::to_path_buf).unwrap_or_default(),
    }
}

/// Prints what `--keep-going` skipped, and every pair without an estimate (its images and
/// why), to stderr. With `keep_going`, pairs that an input error failed (not those the method
/// found no pose for) come back as [`PairsFailed`], for the exit code.
pub fn report_failures(
    run: &relpose_core::pipeline::PairListRun,
    pairs: &[relpose_core::records::PairRecord],
    keep_going: bool,
) -> Option<PairsFailed> {
    if !run.image_failures.is_empty() {
        eprintln!(
            "skipped {} unreadable image(s); their pairs are recorded as failed:",
            run.image_failures.len()
        );
        for f in &run.image_failures {
            eprintln!("  {}", f.error);
        }
    }
    if !run.pairs_without_images.is_empty() {
        eprintln!("skipped {} pair(s) without image paths", run.pairs_without_images.len());
    }
    if run.failed_pairs.is_empty() {
        return None;
    }
    eprintln!("{} of the {} pairs have no estimate:", run.failed_pairs.len(), pairs.len());
    for f in &run.failed_pairs {
        let image = |i: Option<&String>| i.map_or("-", String::as_str).to_owned();
        let p = pairs.get(f.pair);
        let (a, b) =
            (image(p.and_then(|p| p.image_a.as_ref())), image(p.and_then(|p| p.image_b.as_ref())));
        eprintln!("  pair {} ({a}, {b}): {}", f.pair + 1, f.reason);
    }
    let count = run.failed_pairs.iter().filter(|f| f.error).count();
    (keep_going && count > 0).then_some(PairsFailed { count, total: pairs.len() })
}

/// `--keep-going` finished with pairs failed by input errors: the outputs are written, the
/// exit code is [`super::EXIT_PARTIAL`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PairsFailed {
    /// Pairs failed by an input error.
    pub count: usize,
    /// Pairs in the list.
    pub total: usize,
}

impl std::fmt::Display for PairsFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of the {} pairs failed (listed above; recorded as failed in the outputs)",
            self.count, self.total
        )
    }
}

impl std::error::Error for PairsFailed {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threads_are_bounded() {
        assert_eq!(parse_threads("8"), Ok(8));
        assert!(parse_threads("0").is_err());
        assert!(parse_threads("10000").unwrap_err().contains("1 to 256"));
        assert!(parse_threads("many").is_err());
    }
}
