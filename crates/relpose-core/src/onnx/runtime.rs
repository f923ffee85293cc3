//! Finding and loading the ONNX Runtime shared library (`ort` with `load-dynamic`).
//!
//! Loading a shared library runs its code, so relpose only looks where the user (or the
//! administrator) put a runtime on purpose. In order (docs/INFERENCE.md, docs/SECURITY.md):
//!
//! 1. an explicit path (`--runtime`, `runtime=`; a file, or the folder holding the library);
//! 2. `ORT_DYLIB_PATH`;
//! 3. the host's runtime: inside Python, the `onnxruntime` package of the running interpreter
//!    (the binding finds it with `importlib.util.find_spec` and passes it in);
//! 4. the `onnxruntime` package of the active virtual environment (`$VIRTUAL_ENV`);
//! 5. the executable's own installation: the virtual environment it is installed in
//!    (`<venv>/bin/relpose` beside `<venv>/pyvenv.cfg`) or a `.venv` in a folder above it (a
//!    development checkout: `target/release/relpose` -> `.venv`), skipping a `.venv` whose
//!    folder anyone may write to (such as `/tmp`);
//! 6. the user's and the system's Python packages (`~/.local/lib/python3.*/site-packages`,
//!    `/usr/lib/python3/dist-packages`, `/usr/local/lib/python3.*/...`);
//! 7. the system library folders, then the bare library name through the loader's own search
//!    (`LD_LIBRARY_PATH`, the loader cache).
//!
//! It never looks in the working directory, never follows `.pth` files, never looks in the
//! folder relpose was compiled in, and starts no process. The library is loaded once per
//! process; a later explicit request for a different library is an error (one process cannot
//! hold two), and an explicit path that does not exist is always an error.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use super::OnnxError;

/// The command that installs a runtime this crate works with.
pub const INSTALL_HINT: &str =
    "install it with `pip install onnxruntime==1.31.1` or set ORT_DYLIB_PATH to libonnxruntime";

/// The loaded runtime: its environment and where the library came from.
pub(crate) struct Runtime {
    pub(crate) environment: ort::environment::Environment,
    pub(crate) library: PathBuf,
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();
static INIT: Mutex<()> = Mutex::new(());

/// The path of the loaded ONNX Runtime library, if one was loaded.
pub fn loaded_library() -> Option<&'static Path> {
    RUNTIME.get().map(|r| r.library.as_path())
}

/// Loads ONNX Runtime (once) and returns its environment. `explicit` wins over every other
/// place and must exist; once a library is loaded, an `explicit` naming another one is an
/// error. `host` (the host interpreter's runtime) is tried after `ORT_DYLIB_PATH` and gives
/// way to a library already loaded.
pub(crate) fn runtime(
    explicit: Option<&Path>,
    host: Option<&Path>,
) -> Result<&'static Runtime, OnnxError> {
    let asked = explicit.map(|p| resolve_given(p, "the given runtime path")).transpose()?;
    if let Some(rt) = RUNTIME.get() {
        return same_as_loaded(rt, asked);
    }
    let _guard = INIT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(rt) = RUNTIME.get() {
        return same_as_loaded(rt, asked);
    }
    let candidates = match asked {
        Some(path) => vec![path],
        None => candidates(host)?,
    };
    let mut last_error = None;
    for path in &candidates {
        if path.is_absolute() && path.exists() {
            check_entry_points(path)?;
        }
        match ort::init_from(path) {
            Ok(builder) => {
                let environment =
                    builder.with_name("relpose").with_telemetry(false).build().map_err(
                        |source| OnnxError::Runtime {
                            context: format!(
                                "creating the ONNX Runtime environment from {}",
                                path.display()
                            ),
                            source,
                        },
                    )?;
                return Ok(RUNTIME.get_or_init(|| Runtime { environment, library: path.clone() }));
            }
            Err(source) => {
                // A library that exists but cannot be used is reported; a missing one is skipped.
                let exists = path.is_absolute() && path.exists();
                if exists || matches!(source, ort::LoadDynamicError::BadVersion { .. }) {
                    return Err(OnnxError::RuntimeLoad { path: path.clone(), source });
                }
                last_error = Some(source);
            }
        }
    }
    Err(OnnxError::RuntimeNotFound {
        tried: candidates,
        last_error: last_error.map(|e| e.to_string()),
    })
}

/// Checks what `ort` asserts instead of reporting: that the library's `OrtGetApiBase` returns
/// an API base, whose version string and API of the version `ort` was built for are not null.
/// A library that cannot be opened or lacks the symbol passes (ort reports those).
#[allow(unsafe_code)]
fn check_entry_points(path: &Path) -> Result<(), OnnxError> {
    use ort::sys::{ORT_API_VERSION, OrtApiBase};
    let broken = |reason: String| OnnxError::RuntimeBroken { path: path.to_path_buf(), reason };
    // SAFETY: this is the library ort loads next (the trust decision was made when it was
    // chosen, docs/SECURITY.md); opening it twice runs its initialisers once.
    let Ok(library) = (unsafe { libloading::Library::new(path) }) else { return Ok(()) };
    // SAFETY: `OrtGetApiBase` has this signature in every ONNX Runtime version.
    let get_base =
        unsafe { library.get::<unsafe extern "C" fn() -> *const OrtApiBase>(b"OrtGetApiBase\0") };
    let Ok(get_base) = get_base else { return Ok(()) };
    // SAFETY: calling the entry point as ONNX Runtime documents it; every pointer it returns is
    // checked for null before it is read.
    let base = unsafe { get_base() };
    if base.is_null() {
        return Err(broken("its OrtGetApiBase() returned null".into()));
    }
    // SAFETY: `base` is a non-null OrtApiBase of the library, which stays loaded here.
    let (version, api) =
        unsafe { (((*base).GetVersionString)(), ((*base).GetApi)(ORT_API_VERSION)) };
    if version.is_null() {
        return Err(broken("its GetVersionString() returned null".into()));
    }
    if api.is_null() {
        // SAFETY: a non-null version string is NUL-terminated (ONNX Runtime's contract).
        let version = unsafe { std::ffi::CStr::from_ptr(version) }.to_string_lossy();
        return Err(broken(format!(
            "its version {version:?} has no API of version {ORT_API_VERSION} (GetApi returned \
             null; relpose needs ONNX Runtime 1.{ORT_API_VERSION})"
        )));
    }
    // Kept loaded for the process (as ort keeps it), so that ort's own load of the same file
    // finds it open instead of mapping and relocating it a second time.
    let _ = CHECKED_LIBRARY.set(library);
    Ok(())
}

/// The library [`check_entry_points`] opened, held for the process.
static CHECKED_LIBRARY: OnceLock<libloading::Library> = OnceLock::new();

/// `rt`, unless `asked` names a different library than the one loaded.
fn same_as_loaded(
    rt: &'static Runtime,
    asked: Option<PathBuf>,
) -> Result<&'static Runtime, OnnxError> {
    match asked {
        Some(asked) if !same_file(&asked, &rt.library) => {
            Err(OnnxError::RuntimeConflict { loaded: rt.library.clone(), asked })
        }
        _ => Ok(rt),
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// The library files to try, in order, when no explicit path is given.
fn candidates(host: Option<&Path>) -> Result<Vec<PathBuf>, OnnxError> {
    if let Some(env) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        return resolve_given(Path::new(&env), "ORT_DYLIB_PATH").map(|p| vec![p]);
    }
    let mut out = Vec::new();
    let mut push = |lib: Option<PathBuf>| {
        if let Some(lib) = lib
            && !out.contains(&lib)
        {
            out.push(lib);
        }
    };
    if let Some(host) = host {
        push(if host.is_dir() { library_in(host) } else { host.is_file().then(|| host.into()) });
    }
    let mut venvs: Vec<PathBuf> = Vec::new();
    if let Some(v) = std::env::var_os("VIRTUAL_ENV").filter(|v| !v.is_empty()) {
        venvs.push(PathBuf::from(v));
    }
    if let Ok(exe) = std::env::current_exe() {
        venvs.extend(installation_venvs(&exe));
    }
    for venv in &venvs {
        for site in site_packages(venv) {
            push(package_library(&site));
        }
    }
    for site in python_site_dirs(std::env::var_os("HOME").map(PathBuf::from).as_deref()) {
        push(package_library(&site));
    }
    for dir in SYSTEM_DIRS {
        push(library_in(Path::new(dir)));
    }
    // Last: the bare name, found through LD_LIBRARY_PATH and the loader's cache.
    out.push(PathBuf::from(format!(
        "{}onnxruntime{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )));
    Ok(out)
}

const SYSTEM_DIRS: &[&str] = &[
    "/usr/local/lib",
    "/usr/lib",
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/opt/onnxruntime/lib",
    "/opt/homebrew/lib",
];

/// A path given explicitly: the file itself, or the library inside a folder.
fn resolve_given(path: &Path, what: &'static str) -> Result<PathBuf, OnnxError> {
    if path.is_dir() {
        return library_in(path)
            .ok_or_else(|| OnnxError::RuntimeMissingAt { path: path.to_path_buf(), what });
    }
    if path.is_file() {
        Ok(path.to_path_buf())
    } else {
        Err(OnnxError::RuntimeMissingAt { path: path.to_path_buf(), what })
    }
}

/// The ONNX Runtime library in a folder (`libonnxruntime.so`, `.so.1.31.1`, `.dylib`, `.dll`).
pub(crate) fn library_in(dir: &Path) -> Option<PathBuf> {
    let prefix = format!("{}onnxruntime", std::env::consts::DLL_PREFIX);
    let suffix = std::env::consts::DLL_SUFFIX;
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|name| {
                let rest = name.strip_prefix(&prefix);
                rest.is_some_and(|r| {
                    r.starts_with(suffix) || (r.starts_with('.') && r.ends_with(suffix))
                })
            })
        })
        .filter(|p| p.is_file())
        .collect();
    // Prefer the longest (most specific) name: libonnxruntime.so.1.31.1 over a dangling .so;
    // equal lengths in name order, so the choice does not depend on the directory listing.
    found.sort_by(|a, b| b.as_os_str().len().cmp(&a.as_os_str().len()).then(a.cmp(b)));
    found.into_iter().next()
}

/// The virtual environments that belong to the executable at `exe`: the one it is installed
/// in (`<venv>/bin/relpose` with `<venv>/pyvenv.cfg`), then a `.venv` in each folder above it,
/// nearest first. A `.venv` in a folder anyone may write to is skipped.
fn installation_venvs(exe: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Some(bin) = exe.parent() else { return out };
    if let Some(venv) = bin.parent()
        && venv.join("pyvenv.cfg").is_file()
    {
        out.push(venv.to_path_buf());
    }
    for dir in bin.ancestors() {
        let venv = dir.join(".venv");
        if venv.is_dir() && !writable_by_anyone(dir) && !out.contains(&venv) {
            out.push(venv);
        }
    }
    out
}

/// Whether every user may create entries in `dir` (world-writable, such as `/tmp`).
#[cfg(unix)]
fn writable_by_anyone(dir: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(dir).map_or(true, |m| m.permissions().mode() & 0o002 != 0)
}

#[cfg(not(unix))]
fn writable_by_anyone(_dir: &Path) -> bool {
    false
}

/// The `site-packages` folders of a virtual environment.
fn site_packages(venv: &Path) -> Vec<PathBuf> {
    let mut out = python_dirs(&venv.join("lib"), &["site-packages"]);
    out.extend(python_dirs(&venv.join("lib64"), &["site-packages"]));
    let windows = venv.join("Lib").join("site-packages");
    if windows.is_dir() {
        out.push(windows);
    }
    out
}

/// The user's and the system's package folders: `~/.local/lib/python3.*/site-packages`, then
/// `/usr/local/lib/python3.*/{dist,site}-packages`, `/usr/lib/python3/dist-packages` and
/// `/usr/lib{,64}/python3.*/site-packages`.
fn python_site_dirs(home: Option<&Path>) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(home) = home.filter(|h| h.is_absolute()) {
        out.extend(python_dirs(&home.join(".local/lib"), &["site-packages"]));
    }
    out.extend(python_dirs(Path::new("/usr/local/lib"), &["dist-packages", "site-packages"]));
    let debian = Path::new("/usr/lib/python3/dist-packages");
    if debian.is_dir() {
        out.push(debian.to_path_buf());
    }
    out.extend(python_dirs(Path::new("/usr/lib"), &["site-packages"]));
    out.extend(python_dirs(Path::new("/usr/lib64"), &["site-packages"]));
    out
}

/// `lib/python3.*/<name>` folders under `lib`, newest Python first.
fn python_dirs(lib: &Path, names: &[&str]) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(lib) else { return Vec::new() };
    let mut versions: Vec<(Vec<u32>, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let version = name.strip_prefix("python")?;
            let parts: Vec<u32> =
                version.split('.').map(|p| p.parse().ok()).collect::<Option<_>>()?;
            Some((parts, e.path()))
        })
        .collect();
    versions.sort_by(|a, b| b.cmp(a));
    versions
        .into_iter()
        .flat_map(|(_, dir)| names.iter().map(move |n| dir.join(n)))
        .filter(|d| d.is_dir())
        .collect()
}

/// The library of the `onnxruntime` package in a `site-packages` folder.
fn package_library(site: &Path) -> Option<PathBuf> {
    library_in(&site.join("onnxruntime").join("capi"))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn finds_versioned_library_in_folder() {
        let dir = tempfile::tempdir().unwrap();
        assert!(library_in(dir.path()).is_none());
        std::fs::write(dir.path().join("libonnxruntime_providers_shared.so"), b"").unwrap();
        assert!(library_in(dir.path()).is_none());
        std::fs::write(dir.path().join("libonnxruntime.so.1.31.1"), b"").unwrap();
        assert_eq!(library_in(dir.path()).unwrap(), dir.path().join("libonnxruntime.so.1.31.1"));
    }

    #[test]
    fn pth_files_are_not_followed() {
        let dir = tempfile::tempdir().unwrap();
        let site = dir.path().join("site");
        let other = dir.path().join("other");
        std::fs::create_dir_all(other.join("onnxruntime/capi")).unwrap();
        std::fs::create_dir_all(&site).unwrap();
        std::fs::write(other.join("onnxruntime/capi/libonnxruntime.so.1.31.1"), b"").unwrap();
        std::fs::write(site.join("extra.pth"), format!("{}\n", other.display())).unwrap();
        assert_eq!(package_library(&site), None);
        std::fs::create_dir_all(site.join("onnxruntime/capi")).unwrap();
        std::fs::write(site.join("onnxruntime/capi/libonnxruntime.so.1.31.1"), b"").unwrap();
        assert_eq!(
            package_library(&site).unwrap(),
            site.join("onnxruntime/capi/libonnxruntime.so.1.31.1")
        );
    }

    #[test]
    fn the_executables_own_environments() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().canonicalize().unwrap();
        // A development checkout: repo/target/release/relpose -> repo/.venv.
        let repo = root.join("repo");
        std::fs::create_dir_all(repo.join("target/release")).unwrap();
        std::fs::create_dir_all(repo.join(".venv")).unwrap();
        assert_eq!(installation_venvs(&repo.join("target/release/relpose")), [repo.join(".venv")]);
        // Installed into a virtual environment: venv/bin/relpose beside venv/pyvenv.cfg.
        let venv = root.join("env");
        std::fs::create_dir_all(venv.join("bin")).unwrap();
        assert!(installation_venvs(&venv.join("bin/relpose")).is_empty());
        std::fs::write(venv.join("pyvenv.cfg"), "home = /usr/bin\n").unwrap();
        assert_eq!(installation_venvs(&venv.join("bin/relpose")), [venv]);
    }

    #[cfg(unix)]
    #[test]
    fn a_venv_in_a_folder_anyone_may_write_is_skipped() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let shared = dir.path().canonicalize().unwrap().join("shared");
        std::fs::create_dir_all(shared.join(".venv")).unwrap();
        std::fs::create_dir_all(shared.join("bin")).unwrap();
        let exe = shared.join("bin/relpose");
        std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
        assert!(installation_venvs(&exe).is_empty());
        std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o755)).unwrap();
        assert_eq!(installation_venvs(&exe), [shared.join(".venv")]);
    }

    #[test]
    fn python_package_folders_newest_first() {
        let dir = tempfile::tempdir().unwrap();
        let lib = dir.path().join(".local/lib");
        for v in ["python3.9", "python3.12", "python3.10", "pythonx"] {
            std::fs::create_dir_all(lib.join(v).join("site-packages")).unwrap();
        }
        let found = python_site_dirs(Some(dir.path()));
        let user: Vec<&PathBuf> = found.iter().filter(|p| p.starts_with(&lib)).collect();
        assert_eq!(
            user,
            [
                &lib.join("python3.12/site-packages"),
                &lib.join("python3.10/site-packages"),
                &lib.join("python3.9/site-packages")
            ]
        );
        // A relative HOME is not a home.
        assert!(python_site_dirs(Some(Path::new("relative"))).iter().all(|p| p.is_absolute()));
    }

    #[test]
    fn explicit_missing_path_is_an_error() {
        let err =
            resolve_given(Path::new("/nonexistent/libonnxruntime.so"), "the given runtime path")
                .unwrap_err();
        assert!(err.to_string().contains("pip install onnxruntime"), "{err}");
    }

    #[test]
    fn a_different_explicit_runtime_after_loading_is_an_error() {
        let rt = match runtime(None, None) {
            Ok(rt) => rt,
            Err(e) => {
                eprintln!("skipped: no ONNX Runtime here ({e})");
                return;
            }
        };
        // The loaded one, asked for again (as a file or as its folder), is fine.
        assert!(runtime(Some(&rt.library), None).is_ok());
        if let Some(folder) = rt.library.parent().filter(|d| library_in(d).is_some()) {
            let same = same_file(&library_in(folder).unwrap(), &rt.library);
            assert_eq!(runtime(Some(folder), None).is_ok(), same);
        }
        // A missing path is always an error, even with a runtime loaded.
        let err = runtime(Some(Path::new("/nonexistent/libonnxruntime.so")), None).err().unwrap();
        assert!(matches!(err, OnnxError::RuntimeMissingAt { .. }), "{err}");
        // Another library cannot be loaded beside it.
        let dir = tempfile::tempdir().unwrap();
        let other = dir.path().join("libonnxruntime.so.1.31.1");
        std::fs::write(&other, b"").unwrap();
        let err = runtime(Some(&other), None).err().unwrap();
        assert!(matches!(err, OnnxError::RuntimeConflict { .. }), "{err}");
        assert!(err.to_string().contains("already loaded"), "{err}");
        // A host runtime gives way to the loaded one.
        assert!(runtime(None, Some(&other)).is_ok());
    }
}
