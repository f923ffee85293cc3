//! Bounded file reading: nothing a user names is read into memory without a size limit.
//!
//! [`read_limited`] reads at most `max_bytes` (and fails, naming the limit, when the file holds
//! more), so that `/dev/zero`, a FIFO or a mistaken multi-gigabyte file is an error instead of
//! an unbounded allocation. [`max_file_bytes`] is the default limit:
//! [`DEFAULT_MAX_FILE_BYTES`] (1 GiB), or the environment variable [`MAX_FILE_BYTES_ENV`]
//! (`RELPOSE_MAX_FILE_BYTES`, in bytes) where a user needs more.
//!
//! Errors are `std::io::Error`s (kind `FileTooLarge` or `InvalidData`) whose message names the
//! limit, so callers keep their own error variants that carry the path.

use std::io::{ErrorKind, Read};
use std::path::Path;

/// The environment variable that overrides [`DEFAULT_MAX_FILE_BYTES`] (a byte count).
pub const MAX_FILE_BYTES_ENV: &str = "RELPOSE_MAX_FILE_BYTES";

/// The default largest file read into memory: 1 GiB.
pub const DEFAULT_MAX_FILE_BYTES: u64 = 1 << 30;

/// The largest file read into memory: `RELPOSE_MAX_FILE_BYTES` when set, else
/// [`DEFAULT_MAX_FILE_BYTES`]. An unparsable or zero value is an error (not silently ignored).
pub fn max_file_bytes() -> std::io::Result<u64> {
    env_limit(MAX_FILE_BYTES_ENV, DEFAULT_MAX_FILE_BYTES)
}

/// A positive integer limit from the environment variable `name`, or `default` when unset.
pub fn env_limit(name: &str, default: u64) -> std::io::Result<u64> {
    parse_limit(name, std::env::var(name), default)
}

/// [`env_limit`] on a variable's value as `std::env::var` gives it.
fn parse_limit(
    name: &str,
    value: Result<String, std::env::VarError>,
    default: u64,
) -> std::io::Result<u64> {
    let bad = |shown: String| {
        std::io::Error::new(
            ErrorKind::InvalidInput,
            format!("environment variable {name} = {shown} is not a positive integer"),
        )
    };
    match value {
        Err(std::env::VarError::NotPresent) => Ok(default),
        Err(std::env::VarError::NotUnicode(v)) => Err(bad(format!("{v:?}"))),
        Ok(text) => match text.trim().replace('_', "").parse::<u64>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(bad(format!("{text:?}"))),
        },
    }
}

fn too_large(max_bytes: u64) -> std::io::Error {
    std::io::Error::new(
        ErrorKind::FileTooLarge,
        format!(
            "the file holds more than the limit of {max_bytes} bytes (set {MAX_FILE_BYTES_ENV} \
             to read larger files)"
        ),
    )
}

/// Reads a whole file of at most [`max_file_bytes`] (the one limit of every file relpose reads
/// into memory).
pub fn read_bounded(path: &Path) -> std::io::Result<Vec<u8>> {
    read_limited(path, max_file_bytes()?)
}

/// Reads a whole UTF-8 text file of at most [`max_file_bytes`], as [`read_text_limited`].
pub fn read_text_bounded(path: &Path) -> std::io::Result<String> {
    read_text_limited(path, max_file_bytes()?)
}

/// Reads a whole file of at most `max_bytes`. A regular file larger than that fails before
/// anything is read; a stream (device, FIFO) fails once it has delivered more.
pub fn read_limited(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    let meta = file.metadata()?;
    if meta.is_dir() {
        return Err(std::io::Error::new(ErrorKind::IsADirectory, "is a folder, not a file"));
    }
    if meta.is_file() && meta.len() > max_bytes {
        return Err(too_large(max_bytes));
    }
    read_stream_limited(file, if meta.is_file() { Some(meta.len()) } else { None }, max_bytes)
}

/// Reads a reader to its end, failing once it has delivered more than `max_bytes`.
/// `size_hint` (the file length, when known) only sizes the first allocation.
pub fn read_stream_limited(
    reader: impl Read,
    size_hint: Option<u64>,
    max_bytes: u64,
) -> std::io::Result<Vec<u8>> {
    let capacity = size_hint.unwrap_or(0).min(max_bytes).min(1 << 26);
    let mut bytes = Vec::with_capacity(usize::try_from(capacity).unwrap_or(0));
    reader.take(max_bytes.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(max_bytes));
    }
    Ok(bytes)
}

/// Reads a UTF-8 text file of at most `max_bytes`. Fails early (after the first 64 KiB holding
/// one) on a NUL byte, which no text file holds, so binary input such as `/dev/zero` is
/// refused without reading up to the limit.
pub fn read_text_limited(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let mut file = std::fs::File::open(path)?;
    let meta = file.metadata()?;
    if meta.is_dir() {
        return Err(std::io::Error::new(ErrorKind::IsADirectory, "is a folder, not a file"));
    }
    if meta.is_file() && meta.len() > max_bytes {
        return Err(too_large(max_bytes));
    }
    let mut bytes = Vec::new();
    let mut chunk = vec![0u8; 1 << 16];
    loop {
        let n = match file.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk[..n].contains(&0) {
            return Err(std::io::Error::new(
                ErrorKind::InvalidData,
                format!(
                    "holds a NUL byte within its first {} bytes: not a text file",
                    bytes.len() + n
                ),
            ));
        }
        if (bytes.len() + n) as u64 > max_bytes {
            return Err(too_large(max_bytes));
        }
        bytes.extend_from_slice(&chunk[..n]);
    }
    String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            ErrorKind::InvalidData,
            format!("is not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to()),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_files_read_whole() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, "hello\n").unwrap();
        assert_eq!(read_limited(&p, 6).unwrap(), b"hello\n");
        assert_eq!(read_text_limited(&p, 6).unwrap(), "hello\n");
    }

    #[test]
    fn larger_files_fail_naming_the_limit() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        std::fs::write(&p, [1u8; 100]).unwrap();
        let e = read_limited(&p, 99).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::FileTooLarge);
        assert!(e.to_string().contains("99 bytes") && e.to_string().contains(MAX_FILE_BYTES_ENV));
        assert!(read_text_limited(&p, 99).is_err());
        assert!(read_limited(dir.path(), 1000).is_err(), "a folder is not a file");
    }

    #[cfg(unix)]
    #[test]
    fn endless_streams_are_bounded() {
        let zero = Path::new("/dev/zero");
        if !zero.exists() {
            eprintln!("skipped: no /dev/zero");
            return;
        }
        let e = read_limited(zero, 1 << 20).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::FileTooLarge, "{e}");
        // Text reading stops at the first NUL, whatever the limit.
        let e = read_text_limited(zero, u64::MAX).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidData, "{e}");
        assert!(e.to_string().contains("not a text file"), "{e}");
    }

    #[test]
    fn non_utf8_text_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("latin1.txt");
        std::fs::write(&p, b"caf\xe9").unwrap();
        let e = read_text_limited(&p, 100).unwrap_err();
        assert!(e.to_string().contains("offset 3"), "{e}");
    }

    #[test]
    fn env_limits_parse_or_fail() {
        use std::env::VarError;
        let name = "RELPOSE_X";
        assert_eq!(parse_limit(name, Err(VarError::NotPresent), 7).unwrap(), 7);
        assert_eq!(parse_limit(name, Ok("1_000".into()), 7).unwrap(), 1000);
        assert_eq!(parse_limit(name, Ok(" 42 ".into()), 7).unwrap(), 42);
        for bad in ["lots", "0", "-3", ""] {
            let e = parse_limit(name, Ok(bad.into()), 7).unwrap_err();
            assert!(e.to_string().contains(name), "{e}");
        }
    }
}
