//! Checks on output files before any long work: an output must not be one of the inputs,
//! and must be writable (its folder exists or can be made, and takes a new file).

use std::path::Path;

use anyhow::{Context as _, bail};
use relpose_core::atomic;

/// Refuses `out` (named `flag` on the command line) if it is one of `inputs` (what, path)
/// under any spelling, or cannot be written.
pub fn check(flag: &str, out: &Path, inputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    for (what, input) in inputs {
        if atomic::same_file(out, input) {
            bail!(
                "{flag} {} is the {what} {}: writing it would destroy the input; choose another file",
                out.display(),
                input.display()
            );
        }
    }
    atomic::check_writable(out)
        .with_context(|| format!("{flag} {} cannot be written", out.display()))
}

/// [`check`] for an output of records (`--out` of `pairs` and `infer`): also refuses an
/// extension that names no records format (`x.txt` would otherwise be written as JSON).
pub fn check_records(flag: &str, out: &Path, inputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    check(flag, out, inputs)?;
    relpose_core::records::Format::for_output(out).with_context(|| flag.to_owned())?;
    Ok(())
}

/// [`check_records`] for a pair list (`relpose pairs --out`), which may also be an hloc
/// `pairs.txt`.
pub fn check_pair_records(flag: &str, out: &Path, inputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    check(flag, out, inputs)?;
    relpose_core::records::Format::for_pair_output(out).with_context(|| flag.to_owned())?;
    Ok(())
}
