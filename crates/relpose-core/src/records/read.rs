//! Reading pair lists and estimate records: JSON, and CSV rows with named access (Parquet
//! and hloc lists have readers of their own).

use std::path::Path;

use super::estimate::check_estimates;
use super::fields::{entry_location, flattened_vector};
use super::format::is_csv;
use super::{EstimateRecord, Format, PairRecord, RecordsError, hloc, parquet};

pub(crate) fn read_text(path: &Path) -> Result<String, RecordsError> {
    let text = crate::io::read_text_bounded(path)
        .map_err(|source| RecordsError::Io { path: path.to_path_buf(), source })?;
    // A UTF-8 byte-order mark (as some editors and spreadsheet exports write) is not content.
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_owned(),
        None => text,
    })
}

/// Reads a pair list (JSON array, or CSV, Parquet or an hloc `.txt` by extension). An empty list
/// is an error, and so is an entry that [`PairRecord::check`] refuses (named by its CSV line or
/// JSON entry).
pub fn read_pairs(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    let pairs = if is_csv(path) {
        read_pairs_csv(path)?
    } else if Format::from_path(path) == Format::Parquet {
        parquet::read_pairs(path)?
    } else if Format::from_path(path) == Format::Hloc {
        hloc::read(path)?
    } else {
        let pairs: Vec<PairRecord> = serde_json::from_str(&read_text(path)?)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        for (i, p) in pairs.iter().enumerate() {
            p.check().map_err(|message| RecordsError::Invalid {
                path: path.to_path_buf(),
                location: entry_location(i, &p.id_a, &p.id_b),
                message,
            })?;
        }
        pairs
    };
    if pairs.is_empty() {
        return Err(RecordsError::Empty { path: path.to_path_buf() });
    }
    Ok(pairs)
}

/// Reads estimate records (JSON array, or CSV or Parquet by extension); each must pass
/// [`EstimateRecord::check`].
pub fn read_estimates(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    let records = if is_csv(path) {
        read_estimates_csv(path)?
    } else if Format::from_path(path) == Format::Parquet {
        parquet::read_estimates(path)?
    } else {
        let records: Vec<EstimateRecord> = serde_json::from_str(&read_text(path)?)
            .map_err(|source| RecordsError::Json { path: path.to_path_buf(), source })?;
        check_estimates(path, &records)?;
        records
    };
    if records.is_empty() {
        return Err(RecordsError::Empty { path: path.to_path_buf() });
    }
    Ok(records)
}

/// A CSV row with named access.
struct Row<'a> {
    path: &'a Path,
    line: u64,
    headers: &'a csv::StringRecord,
    record: csv::StringRecord,
}

impl Row<'_> {
    fn column(&self, column: &str) -> Option<usize> {
        self.headers.iter().position(|h| h.trim() == column)
    }

    fn cell(&self, column: &str) -> Option<&str> {
        let i = self.column(column)?;
        self.record.get(i).map(str::trim).filter(|s| !s.is_empty())
    }

    fn string(&self, column: &str) -> Option<String> {
        self.cell(column).map(str::to_owned)
    }

    fn invalid(&self, message: String) -> RecordsError {
        RecordsError::Invalid {
            path: self.path.to_path_buf(),
            location: format!("line {}", self.line),
            message,
        }
    }

    fn cell_error(&self, column: &str, value: &str, expected: &'static str) -> RecordsError {
        RecordsError::Cell {
            path: self.path.to_path_buf(),
            line: self.line,
            column: column.to_owned(),
            value: value.to_owned(),
            expected,
        }
    }

    fn parse<T: std::str::FromStr>(
        &self,
        column: &str,
        expected: &'static str,
    ) -> Result<Option<T>, RecordsError> {
        match self.cell(column) {
            None => Ok(None),
            Some(v) => v.parse::<T>().map(Some).map_err(|_| self.cell_error(column, v, expected)),
        }
    }

    /// A number cell: must be finite ("nan" and "inf" parse as numbers but are no values).
    fn number(&self, column: &str) -> Result<Option<f64>, RecordsError> {
        match self.parse::<f64>(column, "a finite number")? {
            Some(v) if !v.is_finite() => Err(self.cell_error(
                column,
                self.cell(column).unwrap_or_default(),
                "a finite number",
            )),
            v => Ok(v),
        }
    }

    /// A vector flattened into columns: all cells set, or all empty (null). Part of the
    /// columns in the header, or part of the cells set, is an error.
    /// `k_{side}_0..k_{side}_8`: a 3x3 K, row-major.
    fn intrinsics(&self, side: &str) -> Result<Option<[f64; 9]>, RecordsError> {
        self.vector(std::array::from_fn(|i| format!("k_{side}_{i}")))
    }

    fn vector<const N: usize>(&self, names: [String; N]) -> Result<Option<[f64; N]>, RecordsError> {
        flattened_vector(
            self.path,
            "header",
            &names,
            |n| self.column(n).is_some(),
            |n| self.number(n),
            |m| self.invalid(m),
        )
    }
}

fn each_csv_row<T>(
    path: &Path,
    mut f: impl FnMut(&Row<'_>) -> Result<T, RecordsError>,
) -> Result<Vec<T>, RecordsError> {
    let csv_err = |source| RecordsError::Csv { path: path.to_path_buf(), source };
    let text = read_text(path)?;
    let mut reader = csv::ReaderBuilder::new().flexible(true).from_reader(text.as_bytes());
    let headers = reader.headers().map_err(csv_err)?.clone();
    let mut out = Vec::new();
    for record in reader.records() {
        let record = record.map_err(csv_err)?;
        let line = record.position().map_or(0, csv::Position::line);
        let row = Row { path, line, headers: &headers, record };
        if row.record.len() != headers.len() {
            return Err(row.invalid(format!(
                "has {} cells but the header has {} columns",
                row.record.len(),
                headers.len()
            )));
        }
        out.push(f(&row)?);
    }
    Ok(out)
}

fn names<const N: usize>(prefix: &str, suffixes: [&str; N]) -> [String; N] {
    suffixes.map(|s| format!("{prefix}_{s}"))
}

fn read_pairs_csv(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    each_csv_row(path, |r| {
        let size = |side: &str| -> Result<Option<[u32; 2]>, RecordsError> {
            let w = r
                .parse::<u32>(&format!("size_{side}_w"), "an integer")?
                .or(r.parse::<u32>(&format!("size_{side}_0"), "an integer")?);
            let h = r
                .parse::<u32>(&format!("size_{side}_h"), "an integer")?
                .or(r.parse::<u32>(&format!("size_{side}_1"), "an integer")?);
            match (w, h) {
                (Some(w), Some(h)) => Ok(Some([w, h])),
                (None, None) => Ok(None),
                _ => Err(r.invalid(format!("size_{side} has a width or a height but not both"))),
            }
        };
        let pair = PairRecord {
            scene: r.string("scene"),
            index_a: r.parse("index_a", "an integer")?,
            index_b: r.parse("index_b", "an integer")?,
            id_a: r.string("id_a"),
            id_b: r.string("id_b"),
            image_a: r.string("image_a"),
            image_b: r.string("image_b"),
            size_a: size("a")?,
            size_b: size("b")?,
            k_a: r.intrinsics("a")?,
            k_b: r.intrinsics("b")?,
            q: r.vector(names("q", ["w", "x", "y", "z"]))?,
            t: r.vector(names("t", ["x", "y", "z"]))?,
            overlap: r.number("overlap")?,
            baseline: r.number("baseline")?,
            axis_angle_deg: r.number("axis_angle_deg")?,
        };
        pair.check().map_err(|message| r.invalid(message))?;
        Ok(pair)
    })
}

fn read_estimates_csv(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    each_csv_row(path, |r| {
        let method = r.string("method").ok_or_else(|| match r.column("method") {
            Some(_) => r.invalid("the method is empty".into()),
            None => {
                RecordsError::MissingColumn { path: path.to_path_buf(), column: "method".into() }
            }
        })?;
        let failed = match r.cell("failed") {
            Some(v) if v.eq_ignore_ascii_case("true") || v == "1" => true,
            Some(v) if v.eq_ignore_ascii_case("false") || v == "0" => false,
            Some(v) => return Err(r.cell_error("failed", v, "true or false")),
            None if r.column("failed").is_some() => {
                return Err(r.invalid("failed is empty, expected true or false".into()));
            }
            None => {
                return Err(RecordsError::MissingColumn {
                    path: path.to_path_buf(),
                    column: "failed".into(),
                });
            }
        };
        let record = EstimateRecord {
            method,
            id_a: r.string("id_a"),
            id_b: r.string("id_b"),
            image_a: r.string("image_a"),
            image_b: r.string("image_b"),
            q: r.vector(names("q", ["w", "x", "y", "z"]))?,
            t: r.vector(names("t", ["x", "y", "z"]))?,
            q_gt: r.vector(names("q_gt", ["w", "x", "y", "z"]))?,
            t_gt: r.vector(names("t_gt", ["x", "y", "z"]))?,
            roe_deg: r.number("roe_deg")?,
            rte_deg: r.number("rte_deg")?,
            failed,
            inliers: r.parse("inliers", "an integer")?,
            time_ms: r.number("time_ms")?.unwrap_or(0.0),
            source: r.string("source"),
            confidence: r.number("confidence")?,
            intrinsics: r.string("intrinsics"),
            k_a: r.intrinsics("a")?,
            k_b: r.intrinsics("b")?,
            degeneracy: r.string("degeneracy"),
            matches: r.parse("matches", "an integer")?,
            match_score: r.number("match_score")?,
            cnn_deg: r.number("cnn_deg")?,
            parallax_deg: r.number("parallax_deg")?,
            rotation_sigma_deg: r.number("rotation_sigma_deg")?,
            translation_sigma_deg: r.number("translation_sigma_deg")?,
        };
        record.check().map_err(|message| r.invalid(message))?;
        Ok(record)
    })
}
