//! Writing output files atomically: the bytes go to a temporary file in the destination's
//! folder, which replaces the destination only once it is complete (flushed, synced, renamed).
//! A full disk, an error half-way or Ctrl-C therefore leaves the previous file intact, never a
//! truncated one. Every file relpose writes goes through [`AtomicFile`] or [`write_atomic`].
//!
//! What the destination is decides how it is written:
//! - a regular file, or nothing yet: atomically, as above;
//! - a symbolic link: followed (to any depth); its target is written atomically and the link
//!   stays a link;
//! - a FIFO or a character device (`/dev/stdout`, `/dev/null`, a named pipe): written directly,
//!   as a shell's `>` would; no atomicity is possible there, so a failure half-way leaves what
//!   was written;
//! - a folder, a block device, a socket: refused with an error naming what it is.

use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written; it replaces its destination on [`AtomicFile::commit`] and vanishes
/// when dropped uncommitted.
#[derive(Debug)]
pub struct AtomicFile {
    writer: Writer,
    path: PathBuf,
}

#[derive(Debug)]
enum Writer {
    /// A temporary file beside the destination (the resolved one, for a link).
    Atomic { file: BufWriter<tempfile::NamedTempFile>, target: PathBuf },
    /// A FIFO or character device, written in place.
    Direct(BufWriter<std::fs::File>),
}

/// How a destination is written (module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Destination {
    /// Atomically, to this path (the destination, or the file its links lead to).
    Atomic(PathBuf),
    /// Directly: a FIFO or a character device.
    Direct,
}

/// The most links followed from a dangling link to the file it names.
const MAX_LINKS: usize = 40;

/// What `path` is and where its bytes go. The kernel follows links (so `/dev/stdout` and
/// `/proc/self/fd/N` are what they point at); a link to nothing yet leads to the file it names.
fn destination(path: &Path) -> io::Result<Destination> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Ok(Destination::Atomic(dangling_target(path)?));
        }
        Err(e) => return Err(e),
    };
    let kind = meta.file_type();
    if kind.is_file() {
        let is_link = std::fs::symlink_metadata(path)?.file_type().is_symlink();
        return Ok(Destination::Atomic(if is_link {
            std::fs::canonicalize(path)?
        } else {
            path.to_path_buf()
        }));
    }
    if kind.is_dir() {
        return Err(io::Error::new(io::ErrorKind::IsADirectory, "is a folder, not a file"));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        if kind.is_fifo() || kind.is_char_device() {
            return Ok(Destination::Direct);
        }
        let what = if kind.is_block_device() { "a block device" } else { "a socket" };
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "is {what}; relpose writes regular files (atomically), FIFOs and character devices"
            ),
        ))
    }
    #[cfg(not(unix))]
    Err(io::Error::new(io::ErrorKind::InvalidInput, "is not a regular file"))
}

/// The file a path that does not exist names: itself, or for a dangling link the end of its
/// chain of links.
fn dangling_target(path: &Path) -> io::Result<PathBuf> {
    let mut target = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&target) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&target)?;
                target = folder_of(&target).join(link);
            }
            _ => return Ok(target),
        }
    }
    Err(io::Error::new(io::ErrorKind::InvalidInput, "is a chain of more than 40 links"))
}

/// The folder `path` is in (`.` for a bare file name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// A temporary file next to `path` (hidden, named after it), with the permissions a new file
/// gets (or those of the file it will replace). `path` is a regular file or does not exist.
fn temporary_beside(path: &Path) -> io::Result<tempfile::NamedTempFile> {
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
    /// Starts writing `path`: creates its folder if needed and a temporary file in it (for a
    /// FIFO or character device, opens it for writing; module docs).
    pub fn create(path: &Path) -> io::Result<Self> {
        let writer = match destination(path)? {
            Destination::Atomic(target) => {
                Writer::Atomic { file: BufWriter::new(temporary_beside(&target)?), target }
            }
            Destination::Direct => {
                Writer::Direct(BufWriter::new(std::fs::OpenOptions::new().write(true).open(path)?))
            }
        };
        Ok(Self { writer, path: path.to_path_buf() })
    }

    /// The destination.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes and syncs the temporary file and renames it over the destination (for a FIFO
    /// or character device: flushes).
    pub fn commit(self) -> io::Result<()> {
        self.complete()?.persist()
    }

    /// Flushes and syncs the temporary file, leaving the rename to [`Complete::persist`].
    fn complete(self) -> io::Result<Complete> {
        Ok(match self.writer {
            Writer::Atomic { file, target } => {
                let file = file.into_inner().map_err(io::IntoInnerError::into_error)?;
                file.as_file().sync_all()?;
                Complete::Atomic { file, target }
            }
            Writer::Direct(mut file) => {
                file.flush()?;
                Complete::Direct
            }
        })
    }

    fn writer(&mut self) -> &mut dyn Write {
        match &mut self.writer {
            Writer::Atomic { file, .. } => file,
            Writer::Direct(file) => file,
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer().write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.writer().write_all(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.writer().flush()
    }
}

/// A file written and synced, waiting for its rename.
#[derive(Debug)]
enum Complete {
    Atomic { file: tempfile::NamedTempFile, target: PathBuf },
    Direct,
}

impl Complete {
    fn persist(self) -> io::Result<()> {
        if let Self::Atomic { file, target } = self {
            file.persist(&target).map_err(|e| e.error)?;
        }
        Ok(())
    }
}

/// Files that go together (an output folder's estimates, summary and figures): each is written
/// and synced to its temporary file by [`FileSet::add`], and only [`FileSet::commit`], once all
/// are complete, renames them over their destinations. A failure while writing (a full disk,
/// an error, Ctrl-C) leaves every destination as it was: all of the new files or none. Only a
/// rename failing part-way (which needs no space) could leave a mix.
#[derive(Debug, Default)]
pub struct FileSet {
    complete: Vec<Complete>,
}

impl FileSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes `path`'s new content with `write` into its temporary file (the destination is not
    /// touched until [`FileSet::commit`]).
    pub fn add<T, E: From<io::Error>>(
        &mut self,
        path: &Path,
        write: impl FnOnce(&mut AtomicFile) -> Result<T, E>,
    ) -> Result<T, E> {
        let mut file = AtomicFile::create(path)?;
        let value = write(&mut file)?;
        self.complete.push(file.complete()?);
        Ok(value)
    }

    /// Renames every file over its destination.
    pub fn commit(self) -> io::Result<()> {
        self.complete.into_iter().try_for_each(Complete::persist)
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

/// Writes `path` atomically through a library that writes files by path (SQLite): `write`
/// fills the temporary file at the path it is given (beside `path`, with a new file's
/// permissions), which is synced and renamed over `path` once `write` succeeds; otherwise it is
/// removed and `path` is untouched.
pub fn write_atomic_at<T, E: From<io::Error>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<T, E>,
) -> Result<T, E> {
    let temp = temporary_beside(path)?;
    let value = write(temp.path())?;
    temp.as_file().sync_all()?;
    temp.persist(path).map_err(|e| e.error)?;
    Ok(value)
}

/// Checks, before any long work, that `path` can be written: it is not a folder or another
/// kind of file relpose refuses, and its folder exists or can be created and takes a new file
/// (a temporary one, removed again). A FIFO or character device is not opened here (opening a
/// FIFO waits for its reader).
pub fn check_writable(path: &Path) -> io::Result<()> {
    match destination(path)? {
        Destination::Atomic(target) => drop(temporary_beside(&target)?),
        Destination::Direct => {}
    }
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

    /// What a destination is before a write (the special-file fuzz below).
    #[derive(Debug, Clone, Copy)]
    enum Kind {
        Missing,
        Regular,
        Folder,
        NullDevice,
    }

    #[cfg(unix)]
    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config { cases: 96, ..Default::default() })]
        /// Any destination (nothing, a file, a folder, /dev/null) behind 0-3 links, written in
        /// full or failing half-way: a file ends with the new bytes only on success, links stay
        /// links, folders and devices stay what they were, no temporary is left.
        #[test]
        fn special_destinations_keep_their_kind(
            kind in proptest::sample::select(vec![Kind::Missing, Kind::Regular, Kind::Folder, Kind::NullDevice]),
            links in 0usize..4,
            fail in proptest::bool::ANY,
            bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..64),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let target = match kind {
                Kind::NullDevice => PathBuf::from("/dev/null"),
                _ => dir.path().join("target"),
            };
            match kind {
                Kind::Regular => std::fs::write(&target, b"old").unwrap(),
                Kind::Folder => std::fs::create_dir(&target).unwrap(),
                Kind::Missing | Kind::NullDevice => {}
            }
            let mut path = target.clone();
            for i in 0..links {
                let link = dir.path().join(format!("link{i}"));
                std::os::unix::fs::symlink(&path, &link).unwrap();
                path = link;
            }
            let result = write_atomic(&path, |w| {
                w.write_all(&bytes)?;
                if fail { Err(io::Error::other("disk full")) } else { Ok(()) }
            });
            for i in 0..links {
                let link = dir.path().join(format!("link{i}"));
                proptest::prop_assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
            }
            match kind {
                Kind::Folder => {
                    proptest::prop_assert!(result.is_err() && target.is_dir());
                }
                Kind::NullDevice => {
                    use std::os::unix::fs::FileTypeExt;
                    proptest::prop_assert_eq!(result.is_ok(), !fail);
                    let meta = std::fs::metadata("/dev/null").unwrap();
                    proptest::prop_assert!(meta.file_type().is_char_device());
                }
                Kind::Missing | Kind::Regular => {
                    proptest::prop_assert_eq!(result.is_ok(), !fail);
                    let now = std::fs::read(&target).ok();
                    let before = matches!(kind, Kind::Regular).then(|| b"old".to_vec());
                    proptest::prop_assert_eq!(now, if fail { before } else { Some(bytes.clone()) });
                }
            }
            proptest::prop_assert!(leftovers(dir.path()).is_empty());
        }
    }

    #[test]
    fn a_file_set_writes_all_of_its_files_or_none() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (dir.path().join("a.json"), dir.path().join("b.svg"), dir.path().join("c"));
        std::fs::write(&a, "old a").unwrap();
        std::fs::write(&b, "old b").unwrap();
        // The third file fails (a full disk): the first two keep their old contents.
        let mut set = FileSet::new();
        set.add(&a, |w| w.write_all(b"new a")).unwrap();
        set.add(&b, |w| w.write_all(b"new b")).unwrap();
        let err = set.add(&c, |w| {
            w.write_all(b"half")?;
            Err::<(), _>(io::Error::other("disk full"))
        });
        assert!(err.is_err());
        drop(set);
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "old b");
        assert!(!c.exists() && leftovers(dir.path()).is_empty(), "{:?}", leftovers(dir.path()));
        // All written: all replaced on commit, not before.
        let mut set = FileSet::new();
        for (p, text) in [(&a, "new a"), (&b, "new b"), (&c, "new c")] {
            set.add(p, |w| w.write_all(text.as_bytes())).unwrap();
        }
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
        set.commit().unwrap();
        for (p, text) in [(&a, "new a"), (&b, "new b"), (&c, "new c")] {
            assert_eq!(std::fs::read_to_string(p).unwrap(), text);
        }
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

    #[cfg(unix)]
    #[test]
    fn links_are_followed_and_stay_links() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.json");
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        let chain = dir.path().join("chain.json");
        std::os::unix::fs::symlink(&link, &chain).unwrap();
        write_atomic(&chain, |w| w.write_all(b"new")).unwrap();
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert!(std::fs::symlink_metadata(&chain).unwrap().file_type().is_symlink());
        // a dangling link: its target is created, in the link's folder
        let dangling = dir.path().join("dangling.json");
        std::os::unix::fs::symlink("made.json", &dangling).unwrap();
        check_writable(&dangling).unwrap();
        write_atomic(&dangling, |w| w.write_all(b"made")).unwrap();
        assert_eq!(std::fs::read_to_string(dir.path().join("made.json")).unwrap(), "made");
        assert!(std::fs::symlink_metadata(&dangling).unwrap().file_type().is_symlink());
        // a loop is an error, not a hang
        let (x, y) = (dir.path().join("x"), dir.path().join("y"));
        std::os::unix::fs::symlink(&y, &x).unwrap();
        std::os::unix::fs::symlink(&x, &y).unwrap();
        let e = write_atomic(&x, |w| w.write_all(b"?")).unwrap_err().to_string();
        assert!(e.contains("symbolic links"), "{e}");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[cfg(unix)]
    #[test]
    fn fifos_and_character_devices_are_written_in_place() {
        use std::os::unix::fs::FileTypeExt as _;
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("out.fifo");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(made.success());
        check_writable(&fifo).unwrap();
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
        };
        write_atomic(&fifo, |w| w.write_all(b"through the pipe")).unwrap();
        assert_eq!(reader.join().unwrap(), "through the pipe");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        // /dev/null stays the device (as root, a rename would have replaced it)
        let null = Path::new("/dev/null");
        check_writable(null).unwrap();
        write_atomic(null, |w| w.write_all(b"gone")).unwrap();
        assert!(std::fs::symlink_metadata(null).unwrap().file_type().is_char_device());
        assert!(leftovers(dir.path()).is_empty());
    }

    #[cfg(unix)]
    #[test]
    fn sockets_are_refused_by_kind() {
        let dir = tempfile::tempdir().unwrap();
        let sock = dir.path().join("s.sock");
        let _listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
        for err in [
            check_writable(&sock).unwrap_err(),
            write_atomic(&sock, |w| w.write_all(b"x")).unwrap_err(),
        ] {
            assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
            assert!(err.to_string().contains("is a socket"), "{err}");
        }
        use std::os::unix::fs::FileTypeExt as _;
        assert!(std::fs::symlink_metadata(&sock).unwrap().file_type().is_socket());
    }
}
