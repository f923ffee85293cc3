//! Finding and loading the ONNX Runtime shared library (`ort` with `load-dynamic`).
//!
//! Lookup order: an explicit path, `ORT_DYLIB_PATH`, the `onnxruntime` package of the active
//! Python (`$VIRTUAL_ENV`, a `.venv` in a folder above the executable, the working directory
//! or the repository relpose was built from, including folders those site-packages reach through `.pth` files, then asking
//! `python3` where the package is), then the system's library search path. The library is
//! loaded once per process; later calls reuse it.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use super::ModelError;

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
/// place; once a library is loaded, later calls return it whatever they ask for.
pub(crate) fn runtime(explicit: Option<&Path>) -> Result<&'static Runtime, ModelError> {
    if let Some(rt) = RUNTIME.get() {
        return Ok(rt);
    }
    let _guard = INIT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(rt) = RUNTIME.get() {
        return Ok(rt);
    }
    let candidates = candidates(explicit)?;
    let mut last_error = None;
    for path in &candidates {
        match ort::init_from(path) {
            Ok(builder) => {
                let environment =
                    builder.with_name("relpose").with_telemetry(false).build().map_err(
                        |source| ModelError::Runtime {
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
                    return Err(ModelError::RuntimeLoad { path: path.clone(), source });
                }
                last_error = Some(source);
            }
        }
    }
    Err(ModelError::RuntimeNotFound {
        tried: candidates,
        last_error: last_error.map(|e| e.to_string()),
    })
}

/// The library files to try, in order.
fn candidates(explicit: Option<&Path>) -> Result<Vec<PathBuf>, ModelError> {
    if let Some(path) = explicit {
        return resolve_given(path, "the given runtime path").map(|p| vec![p]);
    }
    if let Some(env) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        return resolve_given(Path::new(&env), "ORT_DYLIB_PATH").map(|p| vec![p]);
    }
    let mut out = Vec::new();
    if let Some(found) = python_package_library() {
        out.push(found);
    }
    for dir in SYSTEM_DIRS {
        if let Some(lib) = library_in(Path::new(dir)) {
            out.push(lib);
        }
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
fn resolve_given(path: &Path, what: &'static str) -> Result<PathBuf, ModelError> {
    if path.is_dir() {
        return library_in(path)
            .ok_or_else(|| ModelError::RuntimeMissingAt { path: path.to_path_buf(), what });
    }
    if path.exists() {
        Ok(path.to_path_buf())
    } else {
        Err(ModelError::RuntimeMissingAt { path: path.to_path_buf(), what })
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
    // Prefer the longest (most specific) name: libonnxruntime.so.1.31.1 over a dangling .so.
    found.sort_by_key(|p| std::cmp::Reverse(p.as_os_str().len()));
    found.into_iter().next()
}

/// The library of the active Python's `onnxruntime` package.
fn python_package_library() -> Option<PathBuf> {
    let mut venvs: Vec<PathBuf> = Vec::new();
    if let Some(v) = std::env::var_os("VIRTUAL_ENV").filter(|v| !v.is_empty()) {
        venvs.push(PathBuf::from(v));
    }
    // The executable's folder, the working directory, and the repository relpose was built
    // from (a development checkout keeps its `.venv` there while the binary sits in a shared
    // target folder).
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let starts = [
        std::env::current_exe().ok(),
        std::env::current_dir().ok(),
        built_from.canonicalize().ok(),
    ];
    for start in starts.iter().flatten() {
        for dir in start.ancestors() {
            let venv = dir.join(".venv");
            if venv.is_dir() && !venvs.contains(&venv) {
                venvs.push(venv);
            }
        }
    }
    for venv in &venvs {
        for site in site_packages(venv) {
            if let Some(lib) = package_library_in_site(&site) {
                return Some(lib);
            }
        }
    }
    // Ask the interpreters where the package is (does not import it).
    let mut pythons: Vec<PathBuf> =
        venvs.iter().map(|v| v.join("bin").join("python3")).filter(|p| p.exists()).collect();
    pythons.push(PathBuf::from("python3"));
    for python in pythons {
        if let Some(dir) = ask_python(&python)
            && let Some(lib) = library_in(&dir.join("capi"))
        {
            return Some(lib);
        }
    }
    None
}

fn site_packages(venv: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for lib in ["lib", "lib64"] {
        if let Ok(entries) = std::fs::read_dir(venv.join(lib)) {
            for e in entries.flatten() {
                let site = e.path().join("site-packages");
                if e.file_name().to_string_lossy().starts_with("python") && site.is_dir() {
                    out.push(site);
                }
            }
        }
    }
    let windows = venv.join("Lib").join("site-packages");
    if windows.is_dir() {
        out.push(windows);
    }
    out
}

/// `site/onnxruntime/capi`, or the same under a folder a `.pth` file of `site` adds.
fn package_library_in_site(site: &Path) -> Option<PathBuf> {
    if let Some(lib) = library_in(&site.join("onnxruntime").join("capi")) {
        return Some(lib);
    }
    let entries = std::fs::read_dir(site).ok()?;
    for e in entries.flatten() {
        let path = e.path();
        if path.extension().is_some_and(|x| x == "pth")
            && let Ok(text) = std::fs::read_to_string(&path)
        {
            for line in text.lines().map(str::trim) {
                if line.is_empty() || line.starts_with('#') || line.starts_with("import") {
                    continue;
                }
                let extra = site.join(line);
                if let Some(lib) = library_in(&extra.join("onnxruntime").join("capi")) {
                    return Some(lib);
                }
            }
        }
    }
    None
}

fn ask_python(python: &Path) -> Option<PathBuf> {
    let output = std::process::Command::new(python)
        .args([
            "-c",
            "import importlib.util,os;s=importlib.util.find_spec('onnxruntime');print(os.path.dirname(s.origin) if s and s.origin else '')",
        ])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    let text = String::from_utf8(output.stdout).ok()?;
    let dir = text.trim();
    (output.status.success() && !dir.is_empty()).then(|| PathBuf::from(dir))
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
    fn follows_pth_files() {
        let dir = tempfile::tempdir().unwrap();
        let site = dir.path().join("site");
        let other = dir.path().join("other");
        std::fs::create_dir_all(other.join("onnxruntime/capi")).unwrap();
        std::fs::create_dir_all(&site).unwrap();
        std::fs::write(other.join("onnxruntime/capi/libonnxruntime.so.1.31.1"), b"").unwrap();
        std::fs::write(
            site.join("extra.pth"),
            format!("# comment\nimport sys\n{}\n", other.display()),
        )
        .unwrap();
        assert_eq!(
            package_library_in_site(&site).unwrap(),
            other.join("onnxruntime/capi/libonnxruntime.so.1.31.1")
        );
    }

    #[test]
    fn explicit_missing_path_is_an_error() {
        let err =
            resolve_given(Path::new("/nonexistent/libonnxruntime.so"), "the given runtime path")
                .unwrap_err();
        assert!(err.to_string().contains("pip install onnxruntime"), "{err}");
    }
}
