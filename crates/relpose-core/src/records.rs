//! Reading pair lists and reading/writing estimate records (docs/FORMATS.md), as JSON arrays
//! or CSV with vectors flattened (`q_w,q_x,q_y,q_z`, `t_x,t_y,t_z`, `q_gt_w..`, `t_gt_x..`,
//! `k_a_0..k_a_8`, `size_a_w,size_a_h`; null is an empty cell). The format is chosen by the
//! file extension: `.csv` is CSV, `.parquet` Parquet ([`parquet`]), anything else JSON; a pair
//! list may also be an hloc `pairs.txt` ([`hloc`]).

mod columns;
mod estimate;
mod fields;
mod format;
pub mod hloc;
mod pair;
mod parquet;
mod read;
mod write;

pub use columns::{ESTIMATE_COLUMNS, pair_columns};
pub use estimate::EstimateRecord;
pub use format::Format;
pub use hloc::HlocError;
pub use pair::PairRecord;
pub use parquet::MAX_ROWS as MAX_PARQUET_ROWS;
pub(crate) use read::read_text;
pub use read::{read_estimates, read_pairs};
pub use write::{
    estimates_bytes, write_estimates, write_estimates_into, write_pair_records, write_pairs,
};

use std::path::PathBuf;

// What the Parquet reader takes from here.
use fields::{entry_location, flattened_vector};

/// Why a pair list or estimates file could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordsError {
    /// A records file to write has an extension that names no records format.
    #[error(
        "{}: .{extension} names no records format; use .json, .csv or .parquet (or .pq)",
        .path.display()
    )]
    UnknownExtension {
        /// The file.
        path: PathBuf,
        /// Its extension.
        extension: String,
    },
    /// The file could not be read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The JSON is malformed or does not have the documented fields.
    #[error("{}: {source}", .path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// The CSV is malformed.
    #[error("{}: {source}", .path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: csv::Error,
    },
    /// The Parquet file is malformed or could not be encoded.
    #[error("{}: {source}", .path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The Parquet library's error.
        #[source]
        source: ::parquet::errors::ParquetError,
    },
    /// A CSV cell could not be parsed.
    #[error("{}:{line}: column {column}: {value:?} is not {expected}", .path.display())]
    Cell {
        /// The file.
        path: PathBuf,
        /// 1-based line of the file.
        line: u64,
        /// The column name.
        column: String,
        /// The cell.
        value: String,
        /// What it should be.
        expected: &'static str,
    },
    /// A CSV file lacks a required column.
    #[error("{}: no column {column}", .path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column (and, for part of a vector, which of its columns are there).
        column: String,
    },
    /// A record is malformed or holds invalid values (a short CSV row, a zero quaternion, a
    /// non-finite number, an error outside [0, 180]).
    #[error("{}: {location}: {message}", .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Where: `line N` (CSV) or `entry N` (JSON, 1-based, with the view ids).
        location: String,
        /// What is wrong.
        message: String,
    },
    /// The file holds no records.
    #[error("{}: the list is empty", .path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// An hloc pair list could not be read or written.
    #[error(transparent)]
    Hloc(#[from] HlocError),
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
