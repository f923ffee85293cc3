//! What the fields of pair and estimate records share: how vectors and booleans are
//! (de)serialised, the checks of their values, where a JSON entry is, and a vector flattened
//! into CSV or Parquet columns.

use std::path::Path;

use serde::Serialize;

use super::RecordsError;
use crate::metrics::FAILURE_ERROR_DEG;

/// Serialises a record's vector (`q`, `t`, `k_a`, `size_a` ...) as a sequence, not as the
/// tuple serde makes of a fixed-size array: the same JSON array, and a list (not a tuple)
/// in the records the Python binding hands out.
pub(super) fn seq<S: serde::Serializer, T: Serialize, const N: usize>(
    value: &Option<[T; N]>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    match value {
        Some(items) => serializer.collect_seq(items),
        None => serializer.serialize_none(),
    }
}

/// Reads a boolean only from a boolean: the Python binding's deserializer would otherwise
/// take any value's truth (`"false"` as true); JSON's error is unchanged.
pub(super) fn boolean<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<bool, D::Error> {
    struct Boolean;
    impl serde::de::Visitor<'_> for Boolean {
        type Value = bool;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a boolean")
        }
        fn visit_bool<E: serde::de::Error>(self, v: bool) -> Result<bool, E> {
            Ok(v)
        }
    }
    deserializer.deserialize_any(Boolean)
}

/// Checks a vector that must be normalisable (a rotation or a direction).
pub(super) fn check_unit<const N: usize>(
    field: &str,
    what: &'static str,
    v: &Option<[f64; N]>,
) -> Result<(), String> {
    match v {
        Some(v) => crate::pose::normalized(what, *v)
            .map(|_| ())
            .map_err(|e| format!("{field} is not a valid {what}: {e}")),
        None => Ok(()),
    }
}

fn check_finite(field: &str, values: &[f64]) -> Result<(), String> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{field} has the non-finite value {v}")),
        None => Ok(()),
    }
}

pub(super) fn check_angle(field: &str, v: Option<f64>) -> Result<(), String> {
    match v {
        Some(v) if !(0.0..=FAILURE_ERROR_DEG).contains(&v) => {
            Err(format!("{field} {v} is not an angle in [0, 180]"))
        }
        _ => Ok(()),
    }
}

/// Checks that the `k_a` / `k_b` a record holds are finite.
pub(super) fn check_intrinsics(
    k_a: &Option<[f64; 9]>,
    k_b: &Option<[f64; 9]>,
) -> Result<(), String> {
    for (field, k) in [("k_a", k_a), ("k_b", k_b)] {
        check_finite(field, k.as_ref().map_or(&[][..], |k| &k[..]))?;
    }
    Ok(())
}

/// Where JSON entry `i` (0-based) is, for errors: `entry N (id_a-id_b)`.
pub(super) fn entry_location(i: usize, id_a: &Option<String>, id_b: &Option<String>) -> String {
    match (id_a, id_b) {
        (Some(a), Some(b)) => format!("entry {} ({a}-{b})", i + 1),
        _ => format!("entry {}", i + 1),
    }
}

/// A vector flattened into the columns `names` of a CSV or Parquet row: `None` when the file
/// has none of them or every cell is empty; part of the columns in the file (`what` names
/// where they are listed), or part of the cells set, is an error.
pub(super) fn flattened_vector<const N: usize>(
    path: &Path,
    what: &str,
    names: &[String; N],
    has_column: impl Fn(&str) -> bool,
    number: impl Fn(&str) -> Result<Option<f64>, RecordsError>,
    invalid: impl Fn(String) -> RecordsError,
) -> Result<Option<[f64; N]>, RecordsError> {
    let present = names.iter().filter(|n| has_column(n)).count();
    if present == 0 {
        return Ok(None);
    }
    if present < N {
        let missing: Vec<&str> =
            names.iter().filter(|n| !has_column(n)).map(String::as_str).collect();
        return Err(RecordsError::MissingColumn {
            path: path.to_path_buf(),
            column: format!(
                "{} (the {what} has the other columns of {})",
                missing.join(", "),
                names.join(",")
            ),
        });
    }
    let values = names.iter().map(|n| number(n)).collect::<Result<Vec<_>, _>>()?;
    if values.iter().all(Option::is_none) {
        return Ok(None);
    }
    let mut out = [0.0; N];
    for ((o, v), name) in out.iter_mut().zip(&values).zip(names) {
        *o = v.ok_or_else(|| {
            invalid(format!("{name} is empty but other columns of {} are set", names.join(",")))
        })?;
    }
    Ok(Some(out))
}
