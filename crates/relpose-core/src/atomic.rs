//! Writing output files atomically: the bytes go to a temporary file in the destination's
//! folder, which replaces the destination only once it is complete (flushed, synced, renamed).
//! A full disk, an error half-way or Ctrl-C therefore leaves the previous file intact, never a
//! truncated one. Every file relpose writes goes through [`AtomicFile`] or [`write_atomic`].

use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written; it replaces its destination on [`AtomicFile::commit`] and vanishes
/// when dropped uncommitted.
#[derive(Debug)]
pub struct AtomicFile {
    writer: BufWriter<tempfile::NamedTempFile>,
    path: PathBuf,
}

/// The folder `path` is in (`.` for a bare file name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// A temporary file next to `path` (hidden, named after it), with the permissions a new file
/// gets (or those of the file it will replace).
fn temporary_beside(path: &Path) -> io::Result<tempfile::NamedTempFile> {
    if path.is_dir() {
        return Err(io::Error::new(io::ErrorKind::IsADirectory, "is a folder, not a file"));
    }
    let dir = folder_of(path);
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        // A new file as `File::create` makes it (0o666 less the umask), or the replaced file's.
        let mode = std::fs::metadata(path).map_or(0o666, |m| m.permissions().mode() & 0o7777);
        builder.permissions(std::fs::Permissions::from_mode(mode));
    }
    builder.tempfile_in(dir)
}

impl AtomicFile {
    /// Starts writing `path`: creates its folder if needed and a temporary file in it.
    pub fn create(path: &Path) -> io::Result<Self> {
        let file = temporary_beside(path)?;
        Ok(Self { writer: BufWriter::new(file), path: path.to_path_buf() })
    }

    /// The destination.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes and syncs the temporary file and renames it over the destination.
    pub fn commit(self) -> io::Result<()> {
        let file = self.writer.into_inner().map_err(io::IntoInnerError::into_error)?;
        file.as_file().sync_all()?;
        file.persist(&self.path).map_err(|e| e.error)?;
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer.write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.writer.write_all(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.writer.flush()
    }
}

/// Writes `path` atomically with `write`; the destination is untouched when `write` fails.
pub fn write_atomic<T>(
    path: &Path,
    write: impl FnOnce(&mut AtomicFile) -> io::Result<T>,
) -> io::Result<T> {
    let mut file = AtomicFile::create(path)?;
    let value = write(&mut file)?;
    file.commit()?;
    Ok(value)
}

/// Checks, before any long work, that `path` can be written: it is not a folder, and its folder
/// exists or can be created and takes a new file (a temporary one, removed again).
pub fn check_writable(path: &Path) -> io::Result<()> {
    drop(temporary_beside(path)?);
    Ok(())
}

/// Whether `a` and `b` name the same existing file (through links, `..` or other spellings).
pub fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        ma.dev() == mb.dev() && ma.ino() == mb.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (ma, mb);
        matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("estimates.json");
        std::fs::write(&out, "good old contents").unwrap();
        let err = write_atomic(&out, |w| {
            w.write_all(b"[{\"half\": ")?;
            Err::<(), _>(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "disk full");
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "good old contents");
        assert!(leftovers(dir.path()).is_empty(), "{:?}", leftovers(dir.path()));
        // A dropped, uncommitted file leaves nothing either.
        let mut f = AtomicFile::create(&out).unwrap();
        f.write_all(b"partial").unwrap();
        drop(f);
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "good old contents");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn writes_replace_and_create_folders() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("new/deeper/summary.json");
        write_atomic(&out, |w| w.write_all(b"one")).unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "one");
        write_atomic(&out, |w| w.write_all(b"two")).unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "two");
        assert!(leftovers(out.parent().unwrap()).is_empty());
    }

    #[cfg(unix)]
    #[test]
    fn new_files_are_not_private_and_replaced_files_keep_their_mode() {
        use std::os::unix::fs::PermissionsExt as _;
        let dir = tempfile::tempdir().unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        let plain = dir.path().join("plain.txt");
        std::fs::write(&plain, "x").unwrap();
        let out = dir.path().join("out.txt");
        write_atomic(&out, |w| w.write_all(b"x")).unwrap();
        assert_eq!(mode(&out), mode(&plain), "a new file gets the mode File::create gives");
        std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&out, |w| w.write_all(b"y")).unwrap();
        assert_eq!(mode(&out), 0o640);
    }

    #[test]
    fn writability_is_checked_without_leaving_traces() {
        let dir = tempfile::tempdir().unwrap();
        check_writable(&dir.path().join("sub/out.json")).unwrap();
        assert!(dir.path().join("sub").is_dir() && leftovers(&dir.path().join("sub")).is_empty());
        assert!(!dir.path().join("sub/out.json").exists());
        // A folder is not a file.
        let err = check_writable(dir.path()).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::IsADirectory);
        // Under a regular file no folder can be made.
        let file = dir.path().join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(check_writable(&file.join("out.json")).is_err());
    }

    #[test]
    fn same_file_sees_through_spellings() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("pairs.json");
        std::fs::write(&a, "[]").unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let other = dir.path().join("sub/../pairs.json");
        assert!(same_file(&a, &other));
        assert!(!same_file(&a, &dir.path().join("missing.json")));
        let b = dir.path().join("b.json");
        std::fs::write(&b, "[]").unwrap();
        assert!(!same_file(&a, &b));
        #[cfg(unix)]
        {
            let link = dir.path().join("link.json");
            std::os::unix::fs::symlink(&a, &link).unwrap();
            assert!(same_file(&a, &link));
        }
    }
}
