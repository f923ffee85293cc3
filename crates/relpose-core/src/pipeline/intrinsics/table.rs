//! [`IntrinsicsTable`], an intrinsics file's per-image K (CSV or JSON, docs/FORMATS.md).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use serde::Deserialize;

use super::{IntrinsicsError, k_from_params};
use crate::camera::{ImageSize, check_intrinsics};

/// One entry of an intrinsics file (docs/FORMATS.md).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    image: String,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    width: Option<u32>,
    #[serde(default)]
    height: Option<u32>,
}

/// Per-image intrinsics (an intrinsics file): image -> K, with the image size K is for.
/// An entry applies to the pair-list image path written exactly as its `image`, or, when
/// `image` is a bare file name, to every image of that file name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IntrinsicsTable {
    entries: HashMap<String, (Matrix3<f64>, Option<ImageSize>)>,
    /// The file it was read from.
    path: PathBuf,
}

impl IntrinsicsTable {
    /// Reads an intrinsics file: CSV with the header `image,fx,fy,cx,cy[,width,height]`
    /// (`.csv`), else a JSON array of objects with those fields.
    pub fn read(path: &Path) -> Result<Self, IntrinsicsError> {
        let io = |source| IntrinsicsError::Io { path: path.to_path_buf(), source };
        let text = crate::io::read_text_bounded(path).map_err(io)?;
        let bad = |location: String, message: String| IntrinsicsError::File {
            path: path.to_path_buf(),
            location,
            message,
        };
        let mut entries: Vec<(String, Entry)> = Vec::new();
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
            let mut reader =
                csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
            let line_of = |e: &csv::Error| e.position().map_or(1, csv::Position::line);
            let headers = reader
                .headers()
                .map_err(|e| bad(format!("line {}", line_of(&e)), e.to_string()))?
                .clone();
            for row in reader.records() {
                let row = row.map_err(|e| bad(format!("line {}", line_of(&e)), e.to_string()))?;
                let line = format!("line {}", row.position().map_or(0, csv::Position::line));
                let entry: Entry = row
                    .deserialize(Some(&headers))
                    .map_err(|e| bad(line.clone(), e.to_string()))?;
                entries.push((line, entry));
            }
        } else {
            let list: Vec<Entry> = serde_json::from_str(&text)
                .map_err(|e| bad(format!("line {}", e.line()), e.to_string()))?;
            entries
                .extend(list.into_iter().enumerate().map(|(i, e)| (format!("entry {}", i + 1), e)));
        }
        if entries.is_empty() {
            return Err(bad("file".into(), "no entries".into()));
        }
        let mut table = Self { path: path.to_path_buf(), ..Self::default() };
        for (location, e) in entries {
            let k = k_from_params([e.fx, e.fy, e.cx, e.cy]);
            check_intrinsics(&k)
                .map_err(|err| bad(location.clone(), format!("{}: {err}", e.image)))?;
            if ![e.cx, e.cy].iter().all(|v| v.is_finite()) {
                return Err(bad(location, format!("{}: principal point is not finite", e.image)));
            }
            let size = match (e.width, e.height) {
                (Some(w), Some(h)) if w > 0 && h > 0 => Some(ImageSize::new(w, h)),
                (None, None) => None,
                _ => {
                    return Err(bad(
                        location,
                        format!("{}: width and height must both be given and positive", e.image),
                    ));
                }
            };
            if table.entries.insert(e.image.clone(), (k, size)).is_some() {
                return Err(bad(location, format!("{} is listed twice", e.image)));
            }
        }
        Ok(table)
    }

    /// Whether the table has no entries.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Checks that the table names at least one of `images` (pair-list image paths as
    /// written), so that an intrinsics file keyed by other names is an error, not silently
    /// ignored. A run without images, or an empty table, passes.
    pub fn check_names_any<'a>(
        &self,
        images: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), IntrinsicsError> {
        let mut images = images.into_iter().peekable();
        let Some(&first) = images.peek() else { return Ok(()) };
        if self.entries.is_empty() || images.any(|i| self.get(i).is_some()) {
            return Ok(());
        }
        let mut names: Vec<&str> = self.entries.keys().map(String::as_str).collect();
        names.sort_unstable();
        Err(IntrinsicsError::Unused {
            path: self.path.clone(),
            entries: names.len(),
            entry: names[0].to_owned(),
            image: first.to_owned(),
        })
    }

    /// The entry for the pair-list image `image`: by the path as written, else by file name.
    pub(super) fn get(&self, image: &str) -> Option<&(Matrix3<f64>, Option<ImageSize>)> {
        self.entries.get(image).or_else(|| {
            let name = Path::new(image).file_name()?.to_str()?;
            self.entries.get(name).filter(|_| !name.contains(['/', '\\']))
        })
    }
}
