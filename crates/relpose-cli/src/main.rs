//! The `relpose` command line: each subcommand parses its arguments, calls the core and
//! formats the result. Errors reach the user as one sentence and exit code 1; `--keep-going`
//! runs with failed pairs write their outputs, list the pairs and exit 2; Ctrl-C during
//! a long run exits 130 having written nothing; a closed output pipe ends the run quietly.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used, clippy::panic))]

mod commands;

use clap::{Parser, Subcommand};

/// Relative camera pose estimation from two images.
#[derive(Parser)]
#[command(name = "relpose", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once; the size does not matter
enum Command {
    /// List the view pairs of a dataset whose frusta overlap, with ground-truth relative poses.
    Pairs(commands::pairs::Args),
    /// Render synthetic multi-view scenes with exact ground truth.
    Synth(commands::synth::Args),
    /// Estimate the relative pose of image pairs with a model.
    Infer(commands::infer::Args),
    /// Evaluate a model on a pair list with ground truth.
    Eval(commands::eval::Args),
    /// Write estimated relative poses as COLMAP two-view geometries (text).
    ExportColmap(commands::export_colmap::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Pairs(args) => commands::pairs::run(args),
        Command::Synth(args) => commands::synth::run(args),
        Command::Infer(args) => commands::infer::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::ExportColmap(args) => commands::export_colmap::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // The reader of our output has quit (`relpose ... | head`): nothing more to say.
        Err(e) if commands::is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) if commands::interrupt::is_interrupted(&e) => {
            eprintln!("interrupted: stopped before the next batch; nothing was written");
            std::process::ExitCode::from(commands::interrupt::EXIT_INTERRUPTED)
        }
        Err(e) if e.downcast_ref::<commands::model_args::PairsFailed>().is_some() => {
            eprintln!("error: {}", commands::one_sentence(&e));
            std::process::ExitCode::from(commands::model_args::PairsFailed::EXIT_CODE)
        }
        Err(e) => {
            eprintln!("error: {}", commands::one_sentence(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
