//! One grammar for what the subcommands write: `--format` names the format, `--out`'s
//! extension names one too, and the two must agree; results go to standard output (or
//! `--out`), messages to standard error.

use std::io::Write as _;
use std::path::Path;

use anyhow::{Context as _, bail};
use relpose_core::records::{self, EstimateRecord};

/// The format to write: the one given, else the one `--out`'s extension names (`named`),
/// else `default`. A format given and an `--out` extension naming another one are an error
/// (exit code 1, before any work).
pub fn resolve<F: clap::ValueEnum + Copy + PartialEq>(
    given: Option<F>,
    out: Option<&Path>,
    named: Option<F>,
    default: F,
) -> anyhow::Result<F> {
    match (given, named, out) {
        (Some(g), Some(n), Some(out)) if g != n && out.extension().is_some() => bail!(
            "--format {} and --out {} name different formats; give one of them",
            name(g),
            out.display()
        ),
        (Some(g), _, _) => Ok(g),
        (None, Some(n), _) => Ok(n),
        (None, None, _) => Ok(default),
    }
}

/// A format's name on the command line, `csv`.
pub fn name<F: clap::ValueEnum>(format: F) -> String {
    format.to_possible_value().map_or_else(String::new, |v| v.get_name().to_owned())
}

/// `--format`, or `json` where the hidden alias `--json` is given instead (clap refuses the
/// two together).
pub fn with_json_alias<F>(format: Option<F>, json: bool, json_format: F) -> Option<F> {
    format.or(json.then_some(json_format))
}

/// Estimate records as `format` writes them, for standard output or an `--out` whose
/// extension names another format than the one given.
pub fn estimates_bytes(
    estimates: &[EstimateRecord],
    format: records::Format,
) -> anyhow::Result<Vec<u8>> {
    Ok(records::estimates_bytes(Path::new("<stdout>"), estimates, format)?)
}

/// Writes estimate records in `format` to `out` (atomically) or, without one, to standard
/// output.
pub fn write_estimates(
    out: Option<&Path>,
    estimates: &[EstimateRecord],
    format: records::Format,
) -> anyhow::Result<()> {
    match out {
        Some(out) if records::Format::for_output(out).ok() == Some(format) => {
            records::write_estimates(out, estimates)?;
        }
        Some(out) => {
            let bytes = estimates_bytes(estimates, format)?;
            relpose_core::atomic::write_atomic(out, |w| w.write_all(&bytes))
                .with_context(|| format!("writing {}", out.display()))?;
        }
        None if format == records::Format::Json => {
            super::print(&(serde_json::to_string_pretty(estimates)? + "\n"))?;
        }
        None => super::print_bytes(&estimates_bytes(estimates, format)?)?,
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
    enum F {
        Json,
        Csv,
    }

    #[test]
    fn the_format_given_wins_and_must_agree_with_the_extension() {
        let csv = Some(Path::new("e.csv"));
        assert_eq!(resolve(None, None, None, F::Json).unwrap(), F::Json);
        assert_eq!(resolve(None, csv, Some(F::Csv), F::Json).unwrap(), F::Csv);
        assert_eq!(resolve(Some(F::Csv), csv, Some(F::Csv), F::Json).unwrap(), F::Csv);
        let err = resolve(Some(F::Json), csv, Some(F::Csv), F::Json).unwrap_err().to_string();
        assert_eq!(err, "--format json and --out e.csv name different formats; give one of them");
        // No extension (`/dev/stdout`) or one naming no format: the format given.
        let bare = Some(Path::new("/dev/stdout"));
        assert_eq!(resolve(Some(F::Csv), bare, Some(F::Json), F::Json).unwrap(), F::Csv);
        assert_eq!(with_json_alias(None, true, F::Json), Some(F::Json));
        assert_eq!(with_json_alias(Some(F::Csv), false, F::Json), Some(F::Csv));
        assert_eq!(with_json_alias::<F>(None, false, F::Json), None);
    }

    #[test]
    fn estimates_come_back_in_each_format() {
        let pair = records::PairRecord { image_a: Some("a.png".into()), ..Default::default() };
        let estimates = vec![EstimateRecord::new("m", &pair, None, 1.0)];
        let csv = String::from_utf8(estimates_bytes(&estimates, records::Format::Csv).unwrap());
        assert!(csv.unwrap().starts_with("method,"));
        let parquet = estimates_bytes(&estimates, records::Format::Parquet).unwrap();
        assert!(parquet.starts_with(b"PAR1"));
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("estimates");
        write_estimates(Some(&out), &estimates, records::Format::Csv).unwrap();
        assert!(std::fs::read_to_string(&out).unwrap().starts_with("method,"));
    }
}
