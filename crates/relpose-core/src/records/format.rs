//! [`Format`], the format of a pair list or estimates file, as its path names it.

use std::path::Path;

use super::RecordsError;

/// The format of a pair list or estimates file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// A JSON array of objects.
    Json,
    /// CSV, vectors flattened.
    Csv,
    /// Parquet, the columns of the CSV (docs/FORMATS.md).
    Parquet,
    /// An hloc pair list (`.txt`, pair lists only: [`hloc`]).
    ///
    /// [`hloc`]: super::hloc
    Hloc,
}

impl Format {
    /// The format a path's extension names: `.csv` CSV, `.parquet` / `.pq` Parquet, `.txt` an
    /// hloc pair list, else JSON.
    pub fn from_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("csv") => Self::Csv,
            Some("parquet" | "pq") => Self::Parquet,
            Some("txt") => Self::Hloc,
            _ => Self::Json,
        }
    }
}

impl Format {
    /// The format of a records file to write, by its extension: `.json`, `.csv`, `.parquet` or
    /// `.pq`, and JSON for a path without one (`/dev/stdout`). Any other extension is an
    /// error, so that `estimates.txt` is not silently JSON.
    pub fn for_output(path: &Path) -> Result<Self, RecordsError> {
        match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()) {
            None => Ok(Self::Json),
            Some(e) if ["json", "csv", "parquet", "pq"].contains(&e.as_str()) => {
                Ok(Self::from_path(path))
            }
            Some(extension) => {
                Err(RecordsError::UnknownExtension { path: path.to_path_buf(), extension })
            }
        }
    }
}

pub(super) fn is_csv(path: &Path) -> bool {
    Format::from_path(path) == Format::Csv
}
