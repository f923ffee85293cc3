//! hloc pair lists (`pairs.txt`, as Hierarchical-Localization's `pairs_from_*` write them and
//! its matchers read them): one pair a line, two image names separated by whitespace, names
//! relative to an image folder. Blank lines and lines starting with `#` are passed over.
//!
//! A list is read as [`PairRecord`]s with only `image_a` and `image_b`: relative names resolve
//! against the image folder as every pair list's do (`relpose infer --images DIR`, else the
//! list's folder). Written lists hold the names as the records give them; [`relative_to`]
//! makes them relative to an image folder first. A name with whitespace (or empty, or starting
//! with `#` in the first place) cannot be written: the format could not read it back.

use std::path::{Path, PathBuf};

use super::{Format, PairRecord, RecordsError};

/// Why an hloc pair list could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HlocError {
    /// A line holds other than two names.
    #[error(
        "{}:{line}: {count} field(s), expected two image names separated by whitespace \
         (hloc pairs)",
        .path.display()
    )]
    Fields {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// How many whitespace-separated fields the line has.
        count: usize,
    },
    /// A pair to write has no image path.
    #[error("{}: pair {entry} has no {side}: an hloc pair list names images", .path.display())]
    NoImage {
        /// The file (or `<stdout>`).
        path: PathBuf,
        /// 1-based entry of the list.
        entry: usize,
        /// `image_a` or `image_b`.
        side: &'static str,
    },
    /// An image name that an hloc list cannot hold.
    #[error(
        "{}: pair {entry}: the image name {name:?} {why}; an hloc pair list cannot hold it \
         (rename the file, or write JSON or CSV)",
        .path.display()
    )]
    Name {
        /// The file (or `<stdout>`).
        path: PathBuf,
        /// 1-based entry of the list.
        entry: usize,
        /// The name.
        name: String,
        /// What is wrong with it.
        why: &'static str,
    },
}

/// Whether `path` names an hloc list: the extension `.txt` (any case).
pub fn is_hloc_path(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("txt"))
}

impl Format {
    /// The format of a pair list to write, by its extension: `.txt` is an hloc list, the rest
    /// as [`Format::for_output`] (which refuses `.txt` for estimates: an hloc list has no pose).
    pub fn for_pair_output(path: &Path) -> Result<Self, RecordsError> {
        if is_hloc_path(path) { Ok(Self::Hloc) } else { Self::for_output(path) }
    }
}

/// Reads an hloc pair list (bounded in size, a byte-order mark tolerated).
pub(super) fn read(path: &Path) -> Result<Vec<PairRecord>, RecordsError> {
    parse(path, &super::read_text(path)?)
}

fn parse(path: &Path, text: &str) -> Result<Vec<PairRecord>, RecordsError> {
    let mut pairs = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [a, b] = fields[..] else {
            return Err(HlocError::Fields {
                path: path.to_path_buf(),
                line: i + 1,
                count: fields.len(),
            }
            .into());
        };
        pairs.push(PairRecord {
            image_a: Some(a.to_owned()),
            image_b: Some(b.to_owned()),
            ..PairRecord::default()
        });
    }
    Ok(pairs)
}

/// Checks that every pair has two names an hloc list can hold (`path` for the error).
pub(super) fn check(path: &Path, pairs: &[PairRecord]) -> Result<(), HlocError> {
    for (i, p) in pairs.iter().enumerate() {
        for (side, image) in [("image_a", &p.image_a), ("image_b", &p.image_b)] {
            let name = image.as_deref().ok_or_else(|| HlocError::NoImage {
                path: path.to_path_buf(),
                entry: i + 1,
                side,
            })?;
            let why = if name.is_empty() {
                Some("is empty")
            } else if name.chars().any(char::is_whitespace) {
                Some("holds whitespace")
            } else if side == "image_a" && name.starts_with('#') {
                Some("starts with '#' (the line would be a comment)")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(HlocError::Name {
                    path: path.to_path_buf(),
                    entry: i + 1,
                    name: name.to_owned(),
                    why,
                });
            }
        }
    }
    Ok(())
}

/// Writes the pairs [`check`] passed, one `NAME_A NAME_B` line each.
pub(super) fn write(writer: &mut dyn std::io::Write, pairs: &[PairRecord]) -> std::io::Result<()> {
    for p in pairs {
        let (a, b) = (p.image_a.as_deref().unwrap_or(""), p.image_b.as_deref().unwrap_or(""));
        writeln!(writer, "{a} {b}")?;
    }
    writer.flush()
}

/// The pairs with image paths under `root` made relative to it (hloc names images relative to
/// its image folder); other paths are kept as they are (an absolute path reads back as itself).
pub fn relative_to(pairs: &[PairRecord], root: &Path) -> Vec<PairRecord> {
    let rel = |image: &Option<String>| {
        image.as_ref().map(|s| {
            Path::new(s)
                .strip_prefix(root)
                .ok()
                .filter(|r| !r.as_os_str().is_empty())
                .map_or_else(|| s.clone(), |r| r.to_string_lossy().into_owned())
        })
    };
    pairs
        .iter()
        .map(|p| PairRecord { image_a: rel(&p.image_a), image_b: rel(&p.image_b), ..p.clone() })
        .collect()
}

/// The deepest folder that holds every image of `pairs` (absolute paths), or `None` when a
/// pair has a relative path or none, or there are no pairs.
pub fn common_folder(pairs: &[PairRecord]) -> Option<PathBuf> {
    let mut common: Option<PathBuf> = None;
    for image in pairs.iter().flat_map(|p| [&p.image_a, &p.image_b]) {
        let folder = Path::new(image.as_deref()?).parent()?;
        if !folder.is_absolute() {
            return None;
        }
        common = Some(match common {
            None => folder.to_path_buf(),
            Some(c) => c.ancestors().find(|a| folder.starts_with(a))?.to_path_buf(),
        });
    }
    common
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{read_pairs, write_pair_records};

    fn pair(a: &str, b: &str) -> PairRecord {
        PairRecord { image_a: Some(a.into()), image_b: Some(b.into()), ..PairRecord::default() }
    }

    #[test]
    fn reads_names_comments_blank_lines_and_a_bom() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pairs.txt");
        std::fs::write(&p, "\u{feff}# from netvlad\nq/1.jpg db/7.jpg\n\n  a.png\tb.png  \r\n")
            .unwrap();
        let pairs = read_pairs(&p).unwrap();
        assert_eq!(pairs, [pair("q/1.jpg", "db/7.jpg"), pair("a.png", "b.png")]);
        // Only comments: an empty list.
        std::fs::write(&p, "# nothing\n\n").unwrap();
        assert!(matches!(read_pairs(&p), Err(RecordsError::Empty { .. })));
    }

    #[test]
    fn a_line_of_one_or_three_names_is_an_error_naming_the_line() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pairs.txt");
        for (text, line, count) in [("a b\nc\n", 2, 1), ("# x\n\na b c\n", 3, 3)] {
            std::fs::write(&p, text).unwrap();
            let e = read_pairs(&p).unwrap_err();
            let msg = e.to_string();
            assert!(
                matches!(&e, RecordsError::Hloc(HlocError::Fields { line: l, count: c, .. })
                    if *l == line && *c == count),
                "{msg}"
            );
            assert!(msg.contains(&format!("pairs.txt:{line}: {count} field")), "{msg}");
        }
    }

    #[test]
    fn written_lists_read_back_and_bad_names_are_refused_before_writing() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("new/pairs.txt");
        let pairs = [pair("a.png", "sub/b.png"), pair("/abs/c.png", "a.png")];
        write_pair_records(Some(&out), &pairs, Format::Hloc).unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "a.png sub/b.png\n/abs/c.png a.png\n");
        assert_eq!(read_pairs(&out).unwrap(), pairs);
        let refused = d.path().join("other/pairs.txt");
        for (bad, says) in [
            (pair("a b.png", "c.png"), "\"a b.png\" holds whitespace"),
            (pair("a.png", "c\n.png"), "holds whitespace"),
            (pair("#a.png", "c.png"), "starts with '#'"),
            (pair("", "c.png"), "is empty"),
            (PairRecord { image_b: None, ..pair("a.png", "") }, "pair 2 has no image_b"),
        ] {
            let e = write_pair_records(Some(&refused), &[pairs[0].clone(), bad], Format::Hloc)
                .unwrap_err();
            assert!(matches!(e, RecordsError::Hloc(_)), "{e}");
            assert!(e.to_string().contains(says), "{e}");
            assert!(!refused.exists() && !refused.parent().unwrap().exists());
        }
        // '#' is fine as the second name: the line does not start with it.
        write_pair_records(Some(&refused), &[pair("a.png", "#b.png")], Format::Hloc).unwrap();
        assert_eq!(read_pairs(&refused).unwrap(), [pair("a.png", "#b.png")]);
    }

    #[test]
    fn names_relative_to_the_common_folder() {
        let pairs =
            [pair("/d/img/a.png", "/d/img/sub/b.png"), pair("/d/img/c.png", "/d/img/a.png")];
        let root = common_folder(&pairs).unwrap();
        assert_eq!(root, Path::new("/d/img"));
        let rel = relative_to(&pairs, &root);
        assert_eq!(rel, [pair("a.png", "sub/b.png"), pair("c.png", "a.png")]);
        // Outside the root: kept absolute; relative paths: no common folder.
        assert_eq!(relative_to(&pairs, Path::new("/other"))[0], pairs[0]);
        assert_eq!(common_folder(&[pair("a.png", "/d/b.png")]), None);
        assert_eq!(common_folder(&[]), None);
        assert_eq!(
            common_folder(&[pair("/d/x/a.png", "/d/y/b.png")]).as_deref(),
            Some(Path::new("/d"))
        );
    }

    #[test]
    fn txt_is_a_pair_list_format_but_not_an_estimates_one() {
        let p = Path::new("out/pairs.TXT");
        assert_eq!(Format::for_pair_output(p).unwrap(), Format::Hloc);
        assert!(matches!(Format::for_output(p), Err(RecordsError::UnknownExtension { .. })));
        assert_eq!(Format::for_pair_output(Path::new("p.csv")).unwrap(), Format::Csv);
        assert!(Format::for_pair_output(Path::new("p.yaml")).is_err());
    }
}
