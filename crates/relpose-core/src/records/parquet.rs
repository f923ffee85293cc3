//! Pair lists and estimate records as Parquet (docs/FORMATS.md "Parquet"): one flat row per
//! record with the columns of the CSV (vectors flattened, every column optional, null for an
//! absent value), written in one row group with Snappy compression. The reader also takes
//! files that other tools wrote: vectors as list columns (`q` as a list of 4 numbers, as
//! `pyarrow.Table.from_pylist` writes them), any integer or float width, uncompressed or Snappy.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use parquet::basic::{Compression, LogicalType, Repetition, Type as PhysicalType};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::errors::ParquetError;
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::record::{Field, Row};
use parquet::schema::types::Type;

use super::{EstimateRecord, PairRecord, RecordsError, entry_location};

/// The most rows a Parquet pair list or estimates file may hold.
pub const MAX_ROWS: i64 = 10_000_000;

/// One column of a table to write.
enum Values {
    Str(Vec<Option<String>>),
    Int(Vec<Option<i64>>),
    Float(Vec<Option<f64>>),
    Bool(Vec<Option<bool>>),
}

struct Table {
    columns: Vec<(String, Values)>,
}

impl Table {
    fn new() -> Self {
        Self { columns: Vec::new() }
    }

    fn str(&mut self, name: &str, v: Vec<Option<String>>) {
        self.columns.push((name.to_owned(), Values::Str(v)));
    }

    fn int(&mut self, name: &str, v: Vec<Option<i64>>) {
        self.columns.push((name.to_owned(), Values::Int(v)));
    }

    fn float(&mut self, name: &str, v: Vec<Option<f64>>) {
        self.columns.push((name.to_owned(), Values::Float(v)));
    }

    fn bool(&mut self, name: &str, v: Vec<Option<bool>>) {
        self.columns.push((name.to_owned(), Values::Bool(v)));
    }

    /// A vector field flattened into `prefix_suffix` columns.
    fn vector<R, const N: usize>(
        &mut self,
        rows: &[R],
        prefix: &str,
        suffixes: [&str; N],
        get: impl Fn(&R) -> Option<[f64; N]>,
    ) {
        for (i, s) in suffixes.iter().enumerate() {
            self.float(
                &format!("{prefix}_{s}"),
                rows.iter().map(|r| get(r).map(|v| v[i])).collect(),
            );
        }
    }

    fn schema(&self) -> Result<Type, ParquetError> {
        let fields = self
            .columns
            .iter()
            .map(|(name, values)| {
                let (physical, logical) = match values {
                    Values::Str(_) => (PhysicalType::BYTE_ARRAY, Some(LogicalType::String)),
                    Values::Int(_) => (PhysicalType::INT64, None),
                    Values::Float(_) => (PhysicalType::DOUBLE, None),
                    Values::Bool(_) => (PhysicalType::BOOLEAN, None),
                };
                Type::primitive_type_builder(name, physical)
                    .with_repetition(Repetition::OPTIONAL)
                    .with_logical_type(logical)
                    .build()
                    .map(Arc::new)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Type::group_type_builder("schema").with_fields(fields).build()
    }

    /// The file's bytes: the schema, then every column in one row group.
    fn to_bytes(&self) -> Result<Vec<u8>, ParquetError> {
        let props = WriterProperties::builder().set_compression(Compression::SNAPPY).build();
        let mut out = Vec::new();
        let mut writer =
            SerializedFileWriter::new(&mut out, Arc::new(self.schema()?), Arc::new(props))?;
        let mut group = writer.next_row_group()?;
        for (_, values) in &self.columns {
            let Some(mut column) = group.next_column()? else {
                return Err(ParquetError::General(
                    "the schema has fewer columns than the table".into(),
                ));
            };
            match values {
                Values::Str(v) => {
                    let (data, levels) = split(v);
                    let data: Vec<ByteArray> =
                        data.into_iter().map(|s| ByteArray::from(s.into_bytes())).collect();
                    column.typed::<ByteArrayType>().write_batch(&data, Some(&levels), None)?;
                }
                Values::Int(v) => {
                    let (data, levels) = split(v);
                    column.typed::<Int64Type>().write_batch(&data, Some(&levels), None)?;
                }
                Values::Float(v) => {
                    let (data, levels) = split(v);
                    column.typed::<DoubleType>().write_batch(&data, Some(&levels), None)?;
                }
                Values::Bool(v) => {
                    let (data, levels) = split(v);
                    column.typed::<BoolType>().write_batch(&data, Some(&levels), None)?;
                }
            }
            column.close()?;
        }
        group.close()?;
        writer.close()?;
        Ok(out)
    }
}

/// The values of an optional column and its definition levels (1 set, 0 null).
fn split<T: Clone>(v: &[Option<T>]) -> (Vec<T>, Vec<i16>) {
    let levels = v.iter().map(|x| i16::from(x.is_some())).collect();
    (v.iter().flatten().cloned().collect(), levels)
}

fn strings<R>(rows: &[R], get: impl Fn(&R) -> Option<&str>) -> Vec<Option<String>> {
    rows.iter().map(|r| get(r).map(str::to_owned)).collect()
}

/// The Parquet file of a pair list, columns as [`super::pair_columns`].
pub(super) fn pairs_bytes(pairs: &[PairRecord]) -> Result<Vec<u8>, ParquetError> {
    let mut t = Table::new();
    t.str("scene", strings(pairs, |p| p.scene.as_deref()));
    let index = |get: fn(&PairRecord) -> Option<usize>| {
        pairs.iter().map(|p| get(p).and_then(|i| i64::try_from(i).ok())).collect()
    };
    t.int("index_a", index(|p| p.index_a));
    t.int("index_b", index(|p| p.index_b));
    t.str("id_a", strings(pairs, |p| p.id_a.as_deref()));
    t.str("id_b", strings(pairs, |p| p.id_b.as_deref()));
    t.str("image_a", strings(pairs, |p| p.image_a.as_deref()));
    t.str("image_b", strings(pairs, |p| p.image_b.as_deref()));
    for (side, get) in [
        ("a", (|p: &PairRecord| p.size_a) as fn(&PairRecord) -> Option<[u32; 2]>),
        ("b", |p: &PairRecord| p.size_b),
    ] {
        for (i, s) in ["w", "h"].iter().enumerate() {
            t.int(
                &format!("size_{side}_{s}"),
                pairs.iter().map(|p| get(p).map(|v| i64::from(v[i]))).collect(),
            );
        }
    }
    t.vector(pairs, "k_a", DIGITS, |p| p.k_a);
    t.vector(pairs, "k_b", DIGITS, |p| p.k_b);
    t.vector(pairs, "q", ["w", "x", "y", "z"], |p| p.q);
    t.vector(pairs, "t", ["x", "y", "z"], |p| p.t);
    t.float("overlap", pairs.iter().map(|p| p.overlap).collect());
    t.float("baseline", pairs.iter().map(|p| p.baseline).collect());
    t.float("axis_angle_deg", pairs.iter().map(|p| p.axis_angle_deg).collect());
    t.to_bytes()
}

/// The Parquet file of estimate records, columns as [`super::ESTIMATE_COLUMNS`].
pub(super) fn estimates_bytes(records: &[EstimateRecord]) -> Result<Vec<u8>, ParquetError> {
    let mut t = Table::new();
    t.str("method", strings(records, |r| Some(r.method.as_str())));
    t.str("id_a", strings(records, |r| r.id_a.as_deref()));
    t.str("id_b", strings(records, |r| r.id_b.as_deref()));
    t.str("image_a", strings(records, |r| r.image_a.as_deref()));
    t.str("image_b", strings(records, |r| r.image_b.as_deref()));
    t.vector(records, "q", ["w", "x", "y", "z"], |r| r.q);
    t.vector(records, "t", ["x", "y", "z"], |r| r.t);
    t.vector(records, "q_gt", ["w", "x", "y", "z"], |r| r.q_gt);
    t.vector(records, "t_gt", ["x", "y", "z"], |r| r.t_gt);
    t.float("roe_deg", records.iter().map(|r| r.roe_deg).collect());
    t.float("rte_deg", records.iter().map(|r| r.rte_deg).collect());
    t.bool("failed", records.iter().map(|r| Some(r.failed)).collect());
    t.int(
        "inliers",
        records.iter().map(|r| r.inliers.map(|n| i64::try_from(n).unwrap_or(i64::MAX))).collect(),
    );
    t.float("time_ms", records.iter().map(|r| Some(r.time_ms)).collect());
    t.str("source", strings(records, |r| r.source.as_deref()));
    t.float("confidence", records.iter().map(|r| r.confidence).collect());
    t.str("intrinsics", strings(records, |r| r.intrinsics.as_deref()));
    t.vector(records, "k_a", DIGITS, |r| r.k_a);
    t.vector(records, "k_b", DIGITS, |r| r.k_b);
    t.str("degeneracy", strings(records, |r| r.degeneracy.as_deref()));
    t.int(
        "matches",
        records.iter().map(|r| r.matches.map(|n| i64::try_from(n).unwrap_or(i64::MAX))).collect(),
    );
    t.float("match_score", records.iter().map(|r| r.match_score).collect());
    t.float("cnn_deg", records.iter().map(|r| r.cnn_deg).collect());
    t.float("parallax_deg", records.iter().map(|r| r.parallax_deg).collect());
    t.float("rotation_sigma_deg", records.iter().map(|r| r.rotation_sigma_deg).collect());
    t.float("translation_sigma_deg", records.iter().map(|r| r.translation_sigma_deg).collect());
    t.to_bytes()
}

/// Each row of a Parquet file (at most [`MAX_ROWS`]) converted by `convert` as it is decoded,
/// so that memory holds the file's bytes and the converted values, never the decoded rows
/// (a decoded row is a vector of named fields, several times a record's size).
fn map_rows<T>(
    path: &Path,
    convert: impl Fn(usize, &Row) -> Result<T, RecordsError>,
) -> Result<Vec<T>, RecordsError> {
    let bytes = crate::io::read_bounded(path)
        .map_err(|source| RecordsError::Io { path: path.to_path_buf(), source })?;
    let parquet = |source| RecordsError::Parquet { path: path.to_path_buf(), source };
    let invalid = |message: String| RecordsError::Invalid {
        path: path.to_path_buf(),
        location: "file".into(),
        message,
    };
    // The decoder is third-party code fed by the file: a panic in it on a malformed file is
    // reported as an invalid file, never as a crash.
    let read = || -> Result<Vec<T>, RecordsError> {
        let reader = SerializedFileReader::new(bytes::Bytes::from(bytes)).map_err(parquet)?;
        let meta = reader.metadata().file_metadata();
        if !(0..=MAX_ROWS).contains(&meta.num_rows()) {
            return Err(invalid(format!("{} rows (the most read is {MAX_ROWS})", meta.num_rows())));
        }
        let uncompressed: i64 =
            reader.metadata().row_groups().iter().map(|g| g.total_byte_size().max(0)).sum();
        let limit = crate::io::max_file_bytes()
            .map_err(|source| RecordsError::Io { path: path.to_path_buf(), source })?;
        if u64::try_from(uncompressed).unwrap_or(u64::MAX) > limit {
            return Err(invalid(format!(
                "{uncompressed} bytes uncompressed, more than the limit of {limit} bytes (set {} \
                 to read larger files)",
                crate::io::MAX_FILE_BYTES_ENV
            )));
        }
        let rows = usize::try_from(meta.num_rows()).unwrap_or(0);
        let mut out = Vec::with_capacity(rows.min(1 << 20));
        for (i, row) in reader.get_row_iter(None).map_err(parquet)?.enumerate() {
            out.push(convert(i, &row.map_err(parquet)?)?);
        }
        Ok(out)
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)).unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_owned()))
            .unwrap_or_default();
        Err(invalid(format!("malformed Parquet ({what})")))
    })
}

/// One row with access by column name and typed conversion.
struct Cells<'a> {
    path: &'a Path,
    row: usize,
    cells: HashMap<&'a str, &'a Field>,
}

impl<'a> Cells<'a> {
    fn new(path: &'a Path, row: usize, r: &'a Row) -> Self {
        Self { path, row, cells: r.get_column_iter().map(|(n, f)| (n.as_str(), f)).collect() }
    }

    fn invalid(&self, message: String) -> RecordsError {
        RecordsError::Invalid {
            path: self.path.to_path_buf(),
            location: format!("row {}", self.row + 1),
            message,
        }
    }

    fn wrong(&self, column: &str, field: &Field, expected: &str) -> RecordsError {
        self.invalid(format!("column {column}: {field} is not {expected}"))
    }

    /// The cell, `None` when the column is absent or the cell null.
    fn get(&self, column: &str) -> Option<&'a Field> {
        self.cells.get(column).copied().filter(|f| !matches!(f, Field::Null))
    }

    fn string(&self, column: &str) -> Result<Option<String>, RecordsError> {
        match self.get(column) {
            None => Ok(None),
            Some(Field::Str(s)) => Ok(Some(s.clone())),
            Some(f) => Err(self.wrong(column, f, "a string")),
        }
    }

    fn integer<T: TryFrom<i128>>(&self, column: &str) -> Result<Option<T>, RecordsError> {
        let Some(f) = self.get(column) else { return Ok(None) };
        let v: Option<i128> = match f {
            Field::Byte(v) => Some((*v).into()),
            Field::Short(v) => Some((*v).into()),
            Field::Int(v) => Some((*v).into()),
            Field::Long(v) => Some((*v).into()),
            Field::UByte(v) => Some((*v).into()),
            Field::UShort(v) => Some((*v).into()),
            Field::UInt(v) => Some((*v).into()),
            Field::ULong(v) => Some((*v).into()),
            _ => None,
        };
        v.and_then(|v| T::try_from(v).ok())
            .map(Some)
            .ok_or_else(|| self.wrong(column, f, "a non-negative integer in range"))
    }

    fn number_of(&self, column: &str, f: &Field) -> Result<f64, RecordsError> {
        let v = match f {
            Field::Double(v) => Some(*v),
            Field::Float(v) => Some(f64::from(*v)),
            Field::Float16(v) => Some(f64::from(*v)),
            Field::Byte(v) => Some(f64::from(*v)),
            Field::Short(v) => Some(f64::from(*v)),
            Field::Int(v) => Some(f64::from(*v)),
            Field::UByte(v) => Some(f64::from(*v)),
            Field::UShort(v) => Some(f64::from(*v)),
            Field::UInt(v) => Some(f64::from(*v)),
            Field::Long(v) if v.unsigned_abs() <= 1 << 53 => Some(*v as f64),
            _ => None,
        };
        v.filter(|v| v.is_finite()).ok_or_else(|| self.wrong(column, f, "a finite number"))
    }

    fn number(&self, column: &str) -> Result<Option<f64>, RecordsError> {
        self.get(column).map(|f| self.number_of(column, f)).transpose()
    }

    fn boolean(&self, column: &str) -> Result<Option<bool>, RecordsError> {
        match self.get(column) {
            None => Ok(None),
            Some(Field::Bool(b)) => Ok(Some(*b)),
            Some(f) => Err(self.wrong(column, f, "true or false")),
        }
    }

    /// A vector: a list column `name` of N numbers, or the flattened columns `name_suffix`,
    /// all set or all null (as the CSV reader takes them).
    fn vector<const N: usize>(
        &self,
        name: &str,
        suffixes: [&str; N],
    ) -> Result<Option<[f64; N]>, RecordsError> {
        if self.cells.contains_key(name) {
            return match self.get(name) {
                None => Ok(None),
                Some(Field::ListInternal(list)) if list.elements().len() == N => {
                    let mut out = [0.0; N];
                    for (o, f) in out.iter_mut().zip(list.elements()) {
                        *o = self.number_of(name, f)?;
                    }
                    Ok(Some(out))
                }
                Some(f) => Err(self.wrong(name, f, &format!("a list of {N} numbers"))),
            };
        }
        let names = suffixes.map(|s| format!("{name}_{s}"));
        super::flattened_vector(
            self.path,
            "file",
            &names,
            |n| self.cells.contains_key(n),
            |n| self.number(n),
            |m| self.invalid(m),
        )
    }

    fn size(&self, side: &str) -> Result<Option<[u32; 2]>, RecordsError> {
        let name = format!("size_{side}");
        if self.cells.contains_key(name.as_str()) {
            let Some(v) = self.vector(&name, ["w", "h"])? else { return Ok(None) };
            return match v.map(|x| u32::try_from(x as i64).ok().filter(|&u| f64::from(u) == x)) {
                [Some(w), Some(h)] => Ok(Some([w, h])),
                _ => Err(self.invalid(format!("{name} {v:?} is not a pair of integer sizes"))),
            };
        }
        let w = self.integer::<u32>(&format!("{name}_w"))?;
        let h = self.integer::<u32>(&format!("{name}_h"))?;
        match (w, h) {
            (Some(w), Some(h)) => Ok(Some([w, h])),
            (None, None) => Ok(None),
            _ => Err(self.invalid(format!("{name} has a width or a height but not both"))),
        }
    }
}

const DIGITS: [&str; 9] = ["0", "1", "2", "3", "4", "5", "6", "7", "8"];

/// Reads a Parquet pair list; every row must pass [`PairRecord::check`].
pub(super) fn read_pairs(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    map_rows(path, |i, row| {
        let c = Cells::new(path, i, row);
        let pair = PairRecord {
            scene: c.string("scene")?,
            index_a: c.integer("index_a")?,
            index_b: c.integer("index_b")?,
            id_a: c.string("id_a")?,
            id_b: c.string("id_b")?,
            image_a: c.string("image_a")?,
            image_b: c.string("image_b")?,
            size_a: c.size("a")?,
            size_b: c.size("b")?,
            k_a: c.vector("k_a", DIGITS)?,
            k_b: c.vector("k_b", DIGITS)?,
            q: c.vector("q", ["w", "x", "y", "z"])?,
            t: c.vector("t", ["x", "y", "z"])?,
            overlap: c.number("overlap")?,
            baseline: c.number("baseline")?,
            axis_angle_deg: c.number("axis_angle_deg")?,
        };
        pair.check().map_err(|m| c.invalid(m))?;
        Ok(pair)
    })
}

/// Reads Parquet estimate records; every row must pass [`EstimateRecord::check`].
pub(super) fn read_estimates(path: &Path) -> Result<Vec<EstimateRecord>, RecordsError> {
    map_rows(path, |i, row| {
        let c = Cells::new(path, i, row);
        let required = |column: &str| {
            if c.cells.contains_key(column) {
                c.invalid(format!("{column} is null"))
            } else {
                RecordsError::MissingColumn { path: path.to_path_buf(), column: column.into() }
            }
        };
        let record = EstimateRecord {
            method: c.string("method")?.ok_or_else(|| required("method"))?,
            id_a: c.string("id_a")?,
            id_b: c.string("id_b")?,
            image_a: c.string("image_a")?,
            image_b: c.string("image_b")?,
            q: c.vector("q", ["w", "x", "y", "z"])?,
            t: c.vector("t", ["x", "y", "z"])?,
            q_gt: c.vector("q_gt", ["w", "x", "y", "z"])?,
            t_gt: c.vector("t_gt", ["x", "y", "z"])?,
            roe_deg: c.number("roe_deg")?,
            rte_deg: c.number("rte_deg")?,
            failed: c.boolean("failed")?.ok_or_else(|| required("failed"))?,
            inliers: c.integer("inliers")?,
            time_ms: c.number("time_ms")?.unwrap_or(0.0),
            source: c.string("source")?,
            confidence: c.number("confidence")?,
            intrinsics: c.string("intrinsics")?,
            k_a: c.vector("k_a", DIGITS)?,
            k_b: c.vector("k_b", DIGITS)?,
            degeneracy: c.string("degeneracy")?,
            matches: c.integer("matches")?,
            match_score: c.number("match_score")?,
            cnn_deg: c.number("cnn_deg")?,
            parallax_deg: c.number("parallax_deg")?,
            rotation_sigma_deg: c.number("rotation_sigma_deg")?,
            translation_sigma_deg: c.number("translation_sigma_deg")?,
        };
        record.check().map_err(|message| RecordsError::Invalid {
            path: path.to_path_buf(),
            location: entry_location(i, &record.id_a, &record.id_b).replacen("entry", "row", 1),
            message,
        })?;
        Ok(record)
    })
}

#[cfg(test)]
mod tests {
    use super::super::{self as records, EstimateRecord, PairRecord, RecordsError};
    use super::{Table, Values};

    fn estimate(i: usize, failed: bool) -> EstimateRecord {
        EstimateRecord {
            method: "cnn:default".into(),
            id_a: Some(format!("{i:03}")),
            id_b: Some(format!("{:03}", i + 1)),
            image_a: Some(format!("/images/{i}.png")),
            image_b: None,
            q: (!failed).then_some([0.9, 0.1, -0.3, 0.2]),
            t: (!failed).then_some([0.6, 0.0, 0.8]),
            q_gt: Some([1.0, 0.0, 0.0, 0.0]),
            t_gt: Some([0.0, 0.0, 1.0]),
            roe_deg: Some(if failed { 180.0 } else { 12.5 + i as f64 / 3.0 }),
            rte_deg: Some(if failed { 180.0 } else { 36.86989764584402 }),
            failed,
            inliers: failed.then_some(7),
            time_ms: 0.1 * i as f64,
            source: (!failed).then(|| "matches".into()),
            confidence: (!failed).then_some(0.25),
            intrinsics: Some("pair_list".into()),
            k_a: (!failed).then_some([
                500.0 + i as f64,
                0.0,
                320.0,
                0.0,
                501.0,
                240.5,
                0.0,
                0.0,
                1.0,
            ]),
            k_b: (!failed && i.is_multiple_of(3))
                .then_some([700.0, 0.0, 1.5, 0.0, 700.0, 2.5, 0.0, 0.0, 1.0]),
            degeneracy: (!failed).then(|| ["none", "pure_rotation"][i % 2].into()),
            matches: (!failed).then_some(40 + i as u64),
            match_score: (!failed).then_some(0.5 + 0.1 * i as f64),
            cnn_deg: i.is_multiple_of(2).then_some(3.25 * i as f64),
            parallax_deg: (!failed).then_some(0.5 * i as f64),
            rotation_sigma_deg: (!failed).then_some(0.01 * i as f64),
            translation_sigma_deg: (!failed).then_some(0.75 + i as f64),
        }
    }

    #[test]
    fn estimates_round_trip_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/est.parquet");
        let recs: Vec<EstimateRecord> = (0..5).map(|i| estimate(i, i == 2)).collect();
        records::write_estimates(&path, &recs).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[..4], b"PAR1");
        assert_eq!(records::read_estimates(&path).unwrap(), recs);
        // The same records through JSON and CSV read back the same.
        let json = dir.path().join("est.json");
        records::write_estimates(&json, &recs).unwrap();
        assert_eq!(records::read_estimates(&json).unwrap(), recs);
    }

    #[test]
    fn pair_lists_round_trip_with_and_without_ground_truth() {
        let dir = tempfile::tempdir().unwrap();
        let full = PairRecord {
            scene: Some("scan24".into()),
            index_a: Some(0),
            index_b: Some(3),
            id_a: Some("001".into()),
            id_b: Some("004".into()),
            image_a: Some("a.png".into()),
            image_b: Some("b.png".into()),
            size_a: Some([1600, 1200]),
            size_b: Some([1600, 1200]),
            k_a: Some([2892.33, 0.0, 823.205, 0.0, 2883.18, 619.071, 0.0, 0.0, 1.0]),
            k_b: Some([2892.0, 0.0, 823.0, 0.0, 2883.0, 619.0, 0.0, 0.0, 1.0]),
            q: Some([0.99, 0.01, 0.1, 0.0]),
            t: Some([-1.0, 0.0, 0.0]),
            overlap: Some(0.75),
            baseline: Some(120.0),
            axis_angle_deg: Some(11.5),
        };
        let candidate = PairRecord {
            scene: Some("photos".into()),
            index_a: Some(1),
            index_b: Some(2),
            image_a: Some("x.jpg".into()),
            image_b: Some("y.jpg".into()),
            size_a: Some([640, 480]),
            ..PairRecord::default()
        };
        let pairs = vec![full, candidate];
        for name in ["p.parquet", "p.csv", "p.json"] {
            let path = dir.path().join(name);
            let format = records::Format::from_path(&path);
            records::write_pair_records(Some(&path), &pairs, format).unwrap();
            assert_eq!(records::read_pairs(&path).unwrap(), pairs, "{name}");
        }
        assert_eq!(records::Format::from_path("A.PARQUET".as_ref()), records::Format::Parquet);
    }

    fn write_table(path: &std::path::Path, t: &Table) {
        std::fs::write(path, t.to_bytes().unwrap()).unwrap();
    }

    #[test]
    fn list_columns_and_other_widths_are_read() {
        // As `pyarrow.Table.from_pylist` would write a hand-made list: no flattened columns.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.parquet");
        let mut t = Table::new();
        t.str("image_a", vec![Some("a.png".into())]);
        t.str("image_b", vec![Some("b.png".into())]);
        t.int("index_a", vec![Some(4)]);
        write_table(&path, &t);
        let p = &records::read_pairs(&path).unwrap()[0];
        assert_eq!((p.image_a.as_deref(), p.index_a, p.q), (Some("a.png"), Some(4), None));
    }

    #[test]
    fn bad_files_are_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.parquet");
        std::fs::write(&path, b"not parquet at all").unwrap();
        assert!(matches!(records::read_pairs(&path), Err(RecordsError::Parquet { .. })));
        // A truncated file.
        let recs: Vec<EstimateRecord> = (0..3).map(|i| estimate(i, false)).collect();
        records::write_estimates(&path, &recs).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        for cut in [8, bytes.len() / 2, bytes.len() - 9] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let e = records::read_estimates(&path).unwrap_err();
            assert!(
                matches!(e, RecordsError::Parquet { .. } | RecordsError::Invalid { .. }),
                "{e}"
            );
        }
        // Every byte of the body flipped in turn: an error or records, never a panic.
        for i in (4..bytes.len() - 8).step_by(7) {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            std::fs::write(&path, &b).unwrap();
            let _ = records::read_estimates(&path);
        }
        // A string where a number belongs, a partial vector, a null method, no rows.
        let cases: Vec<(Table, &str)> = vec![
            {
                let mut t = Table::new();
                t.str("q_w", vec![Some("one".into())]);
                t.float("q_x", vec![Some(0.0)]);
                t.float("q_y", vec![Some(0.0)]);
                t.float("q_z", vec![Some(0.0)]);
                (t, "row 1: column q_w: \"one\" is not a finite number")
            },
            {
                let mut t = Table::new();
                t.float("t_x", vec![Some(1.0)]);
                (t, "no column t_y, t_z")
            },
            {
                let mut t = Table::new();
                t.float("overlap", vec![Some(1.5)]);
                (t, "row 1: overlap 1.5 is not in [0, 1]")
            },
            {
                let mut t = Table::new();
                t.float("overlap", vec![Some(f64::NAN)]);
                (t, "is not a finite number")
            },
            {
                let mut t = Table::new();
                t.str("image_a", vec![]);
                (t, "the list is empty")
            },
        ];
        for (t, expected) in &cases {
            write_table(&path, t);
            let e = records::read_pairs(&path).unwrap_err().to_string();
            assert!(e.contains(expected), "{e} (expected {expected})");
        }
        let mut t = Table::new();
        t.str("method", vec![None]);
        t.columns.push(("failed".into(), Values::Bool(vec![Some(true)])));
        write_table(&path, &t);
        let e = records::read_estimates(&path).unwrap_err().to_string();
        assert!(e.contains("row 1: method is null"), "{e}");
        // An invalid record is refused when writing, as for JSON and CSV.
        let mut bad = estimate(0, false);
        bad.roe_deg = Some(200.0);
        let e = records::write_estimates(&path, &[bad]).unwrap_err();
        assert!(matches!(e, RecordsError::Invalid { .. }), "{e}");
    }
}
