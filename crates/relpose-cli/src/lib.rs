//! The `relpose` command line as a library: [`run`] parses the arguments, runs the
//! subcommand and returns the exit code. The `relpose` binary calls it, and so does the Python
//! package's `relpose` command (`python -m relpose`), through the extension module.
//!
//! Each subcommand parses its arguments, calls the core and formats the result. Errors reach
//! the user as one sentence and exit code 1; usage errors exit 2; `--keep-going` runs that
//! left input out (failed pairs, unreadable images) write their outputs, say what was left out
//! and exit 3; Ctrl-C during a long run exits 130 having written nothing; a closed output pipe
//! ends the run quietly.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used, clippy::panic))]

mod commands;
#[cfg(test)]
mod reference;

use clap::{Parser, Subcommand};

/// Relative camera pose estimation from two images.
#[derive(Parser)]
#[command(name = "relpose", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Every subcommand takes negative numbers as values (`--min-overlap -1` is then refused by
/// the option's own range check, naming the range, not taken for a flag).
#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once; the size does not matter
enum Command {
    /// List the view pairs of a dataset whose frusta overlap, with ground-truth relative poses.
    #[command(allow_negative_numbers = true)]
    Pairs(commands::pairs::Args),
    /// Render synthetic multi-view scenes with exact ground truth.
    #[command(allow_negative_numbers = true)]
    Synth(commands::synth::Args),
    /// Estimate the relative pose of image pairs with a model.
    #[command(allow_negative_numbers = true)]
    Infer(commands::infer::Args),
    /// Evaluate a model on a pair list with ground truth.
    #[command(allow_negative_numbers = true)]
    Eval(commands::eval::Args),
    /// Write a COLMAP database of matches and two-view geometries (or text two-view geometries).
    #[command(allow_negative_numbers = true)]
    ExportColmap(commands::export_colmap::Args),
}

/// The ONNX Runtime library of the process that hosts the command line (the Python
/// interpreter's `onnxruntime` package, when `relpose` runs through the Python package).
static HOST_RUNTIME: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();

/// Names the host's ONNX Runtime library, tried after `--runtime` and `ORT_DYLIB_PATH` and
/// before the places beside the executable. Only the first call counts.
pub fn set_host_runtime_library(path: std::path::PathBuf) {
    let _ = HOST_RUNTIME.set(path);
}

pub(crate) fn host_runtime_library() -> Option<&'static std::path::Path> {
    HOST_RUNTIME.get().map(|p| p.as_path())
}

/// Runs the command line on `args` (the program name first) and returns the exit code.
pub fn run<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version print to stdout and succeed; usage errors exit 2.
            let code = e.exit_code();
            // A closed pipe while printing help is not an error worth reporting.
            let _ = e.print();
            return u8::try_from(code).unwrap_or(2);
        }
    };
    let result = match cli.command {
        Command::Pairs(args) => commands::pairs::run(args),
        Command::Synth(args) => commands::synth::run(args),
        Command::Infer(args) => commands::infer::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::ExportColmap(args) => commands::export_colmap::run(args),
    };
    match result {
        Ok(()) => 0,
        // The reader of our output has quit (`relpose ... | head`): nothing more to say.
        Err(e) if commands::is_broken_pipe(&e) => 0,
        Err(e) if commands::interrupt::is_interrupted(&e) => {
            eprintln!("interrupted: stopped before the next batch; nothing was written");
            commands::interrupt::EXIT_INTERRUPTED
        }
        Err(e)
            if e.downcast_ref::<commands::model_args::PairsFailed>().is_some()
                || e.downcast_ref::<commands::ImagesSkipped>().is_some() =>
        {
            eprintln!("error: {}", commands::one_sentence(&e));
            commands::EXIT_PARTIAL
        }
        Err(e) => {
            eprintln!("error: {}", commands::one_sentence(&e));
            1
        }
    }
}
