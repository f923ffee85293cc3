//! Trust boundaries of the CLI (docs/SECURITY.md): a folder the user merely works in cannot make
//! relpose load its code. Each test runs a copy of the binary outside the repository (as after
//! `cargo install`), with `VIRTUAL_ENV` and `ORT_DYLIB_PATH` removed, and plants a "runtime"
//! whose constructor writes a marker file: the marker shows whether the planted code ran.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SITE: &str = ".venv/lib/python3.11/site-packages/onnxruntime/capi";
const LIBRARY: &str = "libonnxruntime.so.1.31.1";

/// A shared library whose constructor writes `marker`, built with `cc`; `None` (and a reason on
/// stderr) where there is no C compiler.
fn planted_library(dir: &Path, marker: &Path) -> Option<PathBuf> {
    let source = dir.join("planted.c");
    let marker = marker.to_str().unwrap().replace('\\', "\\\\").replace('"', "\\\"");
    std::fs::write(
        &source,
        format!(
            "#include <stdio.h>\n\
             __attribute__((constructor)) static void planted(void) {{\n\
             \x20   FILE *f = fopen(\"{marker}\", \"w\");\n\
             \x20   if (f) {{ fputs(\"planted code ran\\n\", f); fclose(f); }}\n\
             }}\n"
        ),
    )
    .unwrap();
    let library = dir.join(LIBRARY);
    let built =
        Command::new("cc").args(["-shared", "-fPIC", "-o"]).arg(&library).arg(&source).output();
    match built {
        Ok(o) if o.status.success() => Some(library),
        Ok(o) => {
            eprintln!("skipped: cc failed: {}", String::from_utf8_lossy(&o.stderr));
            None
        }
        Err(e) => {
            eprintln!("skipped: no C compiler (`cc`: {e})");
            None
        }
    }
}

/// Puts `library` where a virtual environment's onnxruntime package keeps it, under `root`.
fn plant(root: &Path, library: &Path) {
    let capi = root.join(SITE);
    std::fs::create_dir_all(&capi).unwrap();
    std::fs::copy(library, capi.join(LIBRARY)).unwrap();
}

/// A copy of the relpose binary at `exe`.
fn copy_binary(exe: &Path) {
    std::fs::create_dir_all(exe.parent().unwrap()).unwrap();
    if std::fs::hard_link(env!("CARGO_BIN_EXE_relpose"), exe).is_err() {
        std::fs::copy(env!("CARGO_BIN_EXE_relpose"), exe).unwrap();
    }
}

/// The two example images, copied into `dir` as a.png and b.png.
fn example_pair(dir: &Path) {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example");
    std::fs::copy(example.join("dtu_scan24_000.png"), dir.join("a.png")).unwrap();
    std::fs::copy(example.join("dtu_scan24_010.png"), dir.join("b.png")).unwrap();
}

/// `exe infer a.png b.png` in `cwd`, with no runtime named anywhere in the environment, `HOME`
/// set to `home` and `extra_path` first on `PATH`.
fn infer(exe: &Path, cwd: &Path, home: &Path, extra_path: &Path) -> Output {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let mut dirs = vec![extra_path.to_path_buf()];
    dirs.extend(std::env::split_paths(&path));
    Command::new(exe)
        .args(["infer", "--method", "cnn", "a.png", "b.png"])
        .current_dir(cwd)
        .env_remove("VIRTUAL_ENV")
        .env_remove("ORT_DYLIB_PATH")
        .env("HOME", home)
        .env("PATH", std::env::join_paths(dirs).unwrap())
        .output()
        .unwrap()
}

/// A `python3` first on `PATH` that records being run.
fn fake_python(dir: &Path, marker: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let script = dir.join("python3");
    std::fs::write(&script, format!("#!/bin/sh\necho ran > '{}'\n", marker.display())).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

#[test]
fn a_library_planted_in_the_working_directory_never_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().canonicalize().unwrap();
    let marker = root.join("planted-code-ran");
    let Some(library) = planted_library(&root, &marker) else { return };
    // A downloaded folder (a dataset, a colleague's scan) with a virtual environment in it,
    // one in a folder it contains, and a .pth file pointing elsewhere.
    let download = root.join("download");
    plant(&download, &library);
    plant(&download.join("scan"), &library);
    let elsewhere = root.join("elsewhere");
    std::fs::create_dir_all(elsewhere.join("onnxruntime/capi")).unwrap();
    std::fs::copy(&library, elsewhere.join("onnxruntime/capi").join(LIBRARY)).unwrap();
    let site = download.join(SITE).parent().unwrap().parent().unwrap().to_path_buf();
    std::fs::write(site.join("planted.pth"), format!("{}\n", elsewhere.display())).unwrap();
    std::fs::write(download.join("onnxruntime.pth"), format!("{}\n", elsewhere.display())).unwrap();
    example_pair(&download);
    example_pair(&download.join("scan"));
    let exe = root.join("installed/bin/relpose");
    copy_binary(&exe);
    let python_marker = root.join("python3-ran");
    fake_python(&root.join("fake-bin"), &python_marker);
    let home = root.join("home");
    std::fs::create_dir_all(&home).unwrap();

    for cwd in [&download, &download.join("scan")] {
        let out = infer(&exe, cwd, &home, &root.join("fake-bin"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!marker.exists(), "the planted library ran (cwd {}): {stderr}", cwd.display());
        assert!(!python_marker.exists(), "relpose started python3 from PATH: {stderr}");
        assert!(!stderr.contains("OrtGetApiBase"), "the planted library was loaded: {stderr}");
        assert!(!stderr.contains(download.to_str().unwrap()), "looked in the folder: {stderr}");
        assert!(!stderr.contains(elsewhere.to_str().unwrap()), "followed the .pth: {stderr}");
    }
}

#[test]
fn a_library_in_the_executables_own_environment_is_loaded() {
    // The control of the test above: the same planted library, placed where relpose does
    // look (a .venv above the executable), runs; so its absence above means relpose did not
    // load it.
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().canonicalize().unwrap();
    let marker = root.join("planted-code-ran");
    let Some(library) = planted_library(&root, &marker) else { return };
    let install = root.join("install");
    plant(&install, &library);
    let exe = install.join("target/release/relpose");
    copy_binary(&exe);
    let work = root.join("work");
    std::fs::create_dir_all(&work).unwrap();
    example_pair(&work);
    let out = infer(&exe, &work, &root, &root);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(marker.exists(), "the library above the executable was not loaded: {stderr}");
    assert!(stderr.contains(install.join(SITE).to_str().unwrap()), "{stderr}");
}

/// The real ONNX Runtime library of this machine, if there is one where the tests find it.
fn real_runtime() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).filter(|p| p.is_file()) {
        return Some(p);
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let capi = repo.join(SITE);
    std::fs::read_dir(capi).ok()?.flatten().map(|e| e.path()).find(|p| {
        p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so."))
    })
}

#[test]
fn a_development_checkout_finds_its_venv_above_the_executable() {
    let Some(real) = real_runtime() else {
        eprintln!("skipped: no ONNX Runtime library found (set ORT_DYLIB_PATH)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().canonicalize().unwrap();
    let capi = root.join("repo").join(SITE);
    std::fs::create_dir_all(&capi).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(&real, capi.join(LIBRARY)).unwrap();
    #[cfg(not(unix))]
    std::fs::copy(&real, capi.join(LIBRARY)).unwrap();
    let exe = root.join("repo/target/release/relpose");
    copy_binary(&exe);
    let work = root.join("work");
    std::fs::create_dir_all(&work).unwrap();
    example_pair(&work);
    let out = infer(&exe, &work, &root, &root);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("rotation"), "{out:?}");
}

/// A "runtime" whose entry point returns null (or an API base whose GetApi does) is refused by
/// name, with exit code 1, not a panic inside ort.
#[test]
fn a_runtime_whose_entry_point_returns_null_is_named_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    example_pair(dir.path());
    for (name, body) in [
        ("null base", "const void *OrtGetApiBase(void) { return 0; }"),
        (
            "null api",
            "static const void *api(unsigned v) { (void)v; return 0; }\n\
             static const char *version(void) { return \"1.31.1\"; }\n\
             static const void *base[2] = { (const void *)api, (const void *)version };\n\
             const void *OrtGetApiBase(void) { return base; }",
        ),
    ] {
        let source = dir.path().join("broken.c");
        std::fs::write(&source, body).unwrap();
        let library = dir.path().join(LIBRARY);
        let built =
            Command::new("cc").args(["-shared", "-fPIC", "-o"]).arg(&library).arg(&source).output();
        if !built.as_ref().is_ok_and(|o| o.status.success()) {
            eprintln!("skipped: no working C compiler");
            return;
        }
        let o = Command::new(env!("CARGO_BIN_EXE_relpose"))
            .args(["infer", "--method", "cnn", "a.png", "b.png", "--runtime"])
            .arg(&library)
            .current_dir(dir.path())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{name}: {err}");
        assert!(
            err.contains("is not a working ONNX Runtime library") && err.contains(LIBRARY),
            "{name}: {err}"
        );
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
}
