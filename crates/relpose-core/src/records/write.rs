//! Writing estimate records and pair lists, atomically, in any records format.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::columns::{estimate_row, pair_row};
use super::estimate::check_estimates;
use super::{
    ESTIMATE_COLUMNS, EstimateRecord, Format, PairRecord, RecordsError, hloc, pair_columns, parquet,
};
use crate::atomic::AtomicFile;

/// Writes estimate records (JSON array, or CSV or Parquet by extension), atomically: the file is
/// replaced only once complete ([`crate::atomic`]); its parent folders are created. Records that
/// [`EstimateRecord::check`] refuses are an error (nothing is written), so that no NaN is
/// written as null and no invalid ground truth as a score.
pub fn write_estimates(path: &Path, records: &[EstimateRecord]) -> Result<(), RecordsError> {
    let io = |source| RecordsError::Io { path: path.to_path_buf(), source };
    // Checked before the file (and its folders) is created.
    let format = checked_format(path, records)?;
    let mut file = AtomicFile::create(path).map_err(io)?;
    write_checked(&mut file, path, format, records)?;
    file.commit().map_err(io)
}

/// [`write_estimates`] into a file being written (one of a [`crate::atomic::FileSet`]), in the
/// format its path names; the caller commits it.
pub fn write_estimates_into(
    file: &mut AtomicFile,
    records: &[EstimateRecord],
) -> Result<(), RecordsError> {
    let path = file.path().to_path_buf();
    let format = checked_format(&path, records)?;
    write_checked(file, &path, format, records)
}

/// Estimate records as `format` writes them (the bytes of the file [`write_estimates`] would
/// write; `label` names the destination in errors), for standard output or a destination whose
/// name gives no format. The same checks as [`write_estimates`].
pub fn estimates_bytes(
    label: &Path,
    records: &[EstimateRecord],
    format: Format,
) -> Result<Vec<u8>, RecordsError> {
    if format == Format::Hloc {
        return Err(RecordsError::Io {
            path: label.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "an hloc list holds pairs, not estimates",
            ),
        });
    }
    check_estimates(label, records)?;
    let mut bytes = Vec::new();
    write_checked(&mut bytes, label, format, records)?;
    Ok(bytes)
}

/// The format `path` names for output, once every record has passed its check.
fn checked_format(path: &Path, records: &[EstimateRecord]) -> Result<Format, RecordsError> {
    let format = Format::for_output(path)?;
    check_estimates(path, records)?;
    Ok(format)
}

/// Writes records [`checked_format`] passed, in `format`, into `file` (for `path`).
fn write_checked(
    file: &mut dyn Write,
    path: &Path,
    format: Format,
    records: &[EstimateRecord],
) -> Result<(), RecordsError> {
    let io = |source| RecordsError::Io { path: path.to_path_buf(), source };
    if format == Format::Parquet {
        let bytes = parquet::estimates_bytes(records)
            .map_err(|source| RecordsError::Parquet { path: path.to_path_buf(), source })?;
        file.write_all(&bytes).map_err(io)?;
    } else if format == Format::Csv {
        let mut w = csv::Writer::from_writer(&mut *file);
        let csv_err = |source| RecordsError::Csv { path: path.to_path_buf(), source };
        w.write_record(ESTIMATE_COLUMNS).map_err(csv_err)?;
        for r in records {
            w.write_record(estimate_row(r)).map_err(csv_err)?;
        }
        w.flush().map_err(io)?;
    } else {
        serde_json::to_writer_pretty(&mut *file, records)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        writeln!(file).map_err(io)?;
    }
    Ok(())
}

/// Writes a generated pair list in `format` to `out` (a file, written atomically with its
/// parent folders created, or standard output when `None`), in the format [`read_pairs`] reads back.
///
/// [`read_pairs`]: super::read_pairs
pub fn write_pairs(
    out: Option<&Path>,
    pairs: &[crate::pairs::Pair],
    format: Format,
) -> Result<(), RecordsError> {
    let records: Vec<PairRecord> = pairs.iter().map(PairRecord::from).collect();
    write_pair_records(out, &records, format)
}

/// Writes a pair list (entries with any fields, e.g. retrieval candidates without ground truth)
/// as [`write_pairs`] does; null fields are `null` in JSON, empty cells in CSV, nulls in Parquet.
pub fn write_pair_records(
    out: Option<&Path>,
    pairs: &[PairRecord],
    format: Format,
) -> Result<(), RecordsError> {
    let label = out.map_or_else(|| PathBuf::from("<stdout>"), Path::to_path_buf);
    let io = |source| RecordsError::Io { path: label.clone(), source };
    if format == Format::Hloc {
        hloc::check(&label, pairs)?;
    }
    let mut file = out.map(AtomicFile::create).transpose().map_err(io)?;
    let mut stdout = std::io::stdout().lock();
    let writer: &mut dyn Write = match &mut file {
        Some(f) => f,
        None => &mut stdout,
    };
    match format {
        Format::Csv => {
            let mut w = csv::Writer::from_writer(writer);
            let csv_err = |source| RecordsError::Csv { path: label.clone(), source };
            w.write_record(pair_columns()).map_err(csv_err)?;
            for r in pairs {
                w.write_record(pair_row(r)).map_err(csv_err)?;
            }
            w.flush().map_err(io)?;
        }
        Format::Parquet => {
            let bytes = parquet::pairs_bytes(pairs)
                .map_err(|source| RecordsError::Parquet { path: label.clone(), source })?;
            writer.write_all(&bytes).and_then(|()| writer.flush()).map_err(io)?;
        }
        Format::Json => {
            serde_json::to_writer_pretty(&mut *writer, pairs)
                .map_err(|source| RecordsError::Json { path: label.clone(), source })?;
            writeln!(writer).and_then(|()| writer.flush()).map_err(io)?;
        }
        Format::Hloc => hloc::write(writer, pairs).map_err(io)?,
    }
    match file {
        Some(f) => f.commit().map_err(io),
        None => Ok(()),
    }
}
