//! End-to-end tests of what the CLI writes and when: no flag silently ignored, arguments and
//! outputs checked before the work, outputs replaced whole, a closed pipe and Ctrl-C handled.
//! They use the tiny fixture model and need ONNX Runtime (as `infer_eval.rs`).

use std::io::Read as _;
use std::path::Path;
use std::process::{Output, Stdio};

use crate::common::{
    eval_tiny as eval, one_line_failure, relpose, scene, scene_sized, stderr, tiny_model,
};
use relpose_core::records::{self, EstimateRecord};

fn infer_list(list: &Path, extra: &[&str]) -> Output {
    relpose()
        .args(["infer", "--method", "cnn", "--pairs"])
        .arg(list)
        .arg("--model")
        .arg(tiny_model())
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn infer_two_images_writes_out_as_the_list_does() {
    let dir = tempfile::tempdir().unwrap();
    scene(dir.path(), 2);
    let (a, b) = (dir.path().join("images/000.png"), dir.path().join("images/001.png"));
    for name in ["one.json", "one.csv"] {
        let out = dir.path().join(name);
        let o = relpose()
            .args(["infer", "--method", "cnn"])
            .arg(&a)
            .arg(&b)
            .arg("--out")
            .arg(&out)
            .arg("--model")
            .arg(tiny_model())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let recs = records::read_estimates(&out).unwrap();
        assert_eq!(recs.len(), 1);
        let r = &recs[0];
        assert_eq!(r.method, "cnn:tiny_model");
        assert_eq!(r.image_a.as_deref(), Some(a.to_str().unwrap()));
        assert!(!r.failed && r.q.is_some() && r.t.is_some() && r.roe_deg.is_none());
        // The pose is still printed.
        assert!(crate::common::stdout(&o).contains("rotation angle:"));
    }
    // Flags that only mean something for a pair list are refused, not ignored.
    for flag in [&["--keep-going"][..], &["--no-cache"], &["--images", "."]] {
        let o = relpose()
            .args(["infer", "--method", "cnn"])
            .arg(&a)
            .arg(&b)
            .args(flag)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{flag:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("--pairs"), "{flag:?}: {}", stderr(&o));
    }
}

#[test]
fn keep_going_works_with_no_cache() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    std::fs::write(dir.path().join("images/001.png"), b"broken").unwrap();
    let out = dir.path().join("est.json");
    let o = infer_list(&list, &["--no-cache", "--keep-going", "--out", out.to_str().unwrap()]);
    // the outputs are written; the failed pairs are listed and the exit code says so
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipped 1 unreadable image"), "{}", stderr(&o));
    assert!(stderr(&o).contains("2 of the 3 pairs have no estimate:"), "{}", stderr(&o));
    assert!(stderr(&o).contains("pair 1 (images/000.png, images/001.png): "), "{}", stderr(&o));
    let recs = records::read_estimates(&out).unwrap();
    let failed: Vec<bool> = recs.iter().map(|r| r.failed).collect();
    // Pairs (0,1), (0,2), (1,2): the two with image 1 fail.
    assert_eq!(failed, [true, false, true]);
    // Without --keep-going it stops, as with the cache.
    let o = infer_list(&list, &["--no-cache"]);
    one_line_failure(&o, "001.png");
}

/// Records of `method` for `pairs` with their own ground truth (exact estimates).
fn oracle(method: &str, list: &Path) -> Vec<EstimateRecord> {
    records::read_pairs(list)
        .unwrap()
        .iter()
        .map(|p| {
            let pose = relpose_core::RelativePose::from_raw(p.q.unwrap(), p.t.unwrap()).unwrap();
            EstimateRecord::new(method, p, Some(&pose), 1.0)
        })
        .collect()
}

#[test]
fn compare_records_must_be_for_the_pair_list() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 4);
    // Another pair list: other views (ids 010..), as if from another scene.
    let other_dir = tempfile::tempdir().unwrap();
    let other_list = scene(other_dir.path(), 3);
    let mut text = std::fs::read_to_string(&other_list).unwrap();
    for k in 0..3 {
        text = text.replace(&format!("00{k}"), &format!("01{k}"));
    }
    std::fs::write(&other_list, text).unwrap();
    let foreign = dir.path().join("foreign.json");
    records::write_estimates(&foreign, &oracle("sift", &other_list)).unwrap();
    let out = dir.path().join("eval");
    let o = eval(&list, &out, &["--compare", foreign.to_str().unwrap()]);
    one_line_failure(&o, "none of the 3 records of sift is for a pair of");
    assert!(!out.join("estimates.json").exists(), "nothing is written");
    // Part of the list: said how much, and the summary counts only those pairs.
    let mut part = oracle("sift", &list);
    part.truncate(4);
    part.extend(oracle("sift", &other_list));
    let partial = dir.path().join("partial.csv");
    records::write_estimates(&partial, &part).unwrap();
    let o = eval(&list, &out, &["--compare", partial.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "sift has records for 4 of the 6 pairs; 3 of its 7 records are for other pairs"
        ),
        "{}",
        stderr(&o)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary[1]["method"], "sift");
    assert_eq!(summary[1]["roe"]["count"], 4);
}

#[test]
fn max_deg_is_checked_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let out = dir.path().join("eval");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("estimates.json"), "previous run").unwrap();
    for bad in ["inf", "1e9", "0", "-5", "nan", "0.1", "181", "ten"] {
        let o = eval(&list, &out, &[&format!("--max-deg={bad}")]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
        assert!(stderr(&o).contains("--max-deg"), "{bad}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "{bad}: {}", stderr(&o));
        assert_eq!(std::fs::read_to_string(out.join("estimates.json")).unwrap(), "previous run");
    }
    let o = eval(&list, &out, &["--max-deg", "180"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Runs `cmd` with its standard output closed before it writes anything, as `| head -0`.
fn with_closed_stdout(cmd: &mut std::process::Command) -> Output {
    let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    child.wait_with_output().unwrap()
}

#[test]
fn a_closed_pipe_ends_every_command_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let (a, b) = (dir.path().join("images/000.png"), dir.path().join("images/001.png"));
    let model = tiny_model();
    let ev = dir.path().join("ev");
    let rig = ["pairs", "--rig", "--min-overlap", "0"];
    let runs: Vec<Vec<&std::ffi::OsStr>> = vec![
        vec!["infer".as_ref(), a.as_ref(), b.as_ref(), "--model".as_ref(), model.as_ref()],
        vec!["infer".as_ref(), a.as_ref(), b.as_ref(), "--json".as_ref()],
        vec![
            "infer".as_ref(),
            "--pairs".as_ref(),
            list.as_ref(),
            "--model".as_ref(),
            model.as_ref(),
        ],
        vec![
            "eval".as_ref(),
            "--pairs".as_ref(),
            list.as_ref(),
            "--model".as_ref(),
            model.as_ref(),
            "--out-dir".as_ref(),
            ev.as_ref(),
        ],
        rig.iter().map(|s| s.as_ref()).collect(),
        rig.iter().map(|s| s.as_ref()).chain(["--format".as_ref(), "csv".as_ref()]).collect(),
    ];
    for args in runs {
        let o = with_closed_stdout(relpose().args(&args));
        let err = stderr(&o);
        assert!(o.status.success(), "{args:?}: {:?} {err}", o.status);
        assert!(!err.contains("panicked") && !err.contains("error"), "{args:?}: {err}");
    }
}

/// Opens `path` for reading, runs `run`, and returns what the old handle still reads.
fn old_contents_after(path: &Path, run: impl FnOnce()) -> String {
    let mut reader = std::fs::File::open(path).unwrap();
    run();
    let mut old = String::new();
    reader.read_to_string(&mut old).unwrap();
    old
}

/// The files in `dir` whose names end in `.tmp` (left-over temporary files).
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn outputs_are_replaced_whole_not_rewritten_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let old = "previous good records\n";
    // infer --out
    let out = dir.path().join("est.json");
    std::fs::write(&out, old).unwrap();
    let seen = old_contents_after(&out, || {
        assert!(infer_list(&list, &["--out", out.to_str().unwrap()]).status.success());
    });
    assert_eq!(seen, old);
    assert_eq!(records::read_estimates(&out).unwrap().len(), 3);
    // eval's files
    let ev = dir.path().join("ev");
    std::fs::create_dir(&ev).unwrap();
    for f in ["estimates.json", "summary.json", "roe.svg", "rte.png"] {
        std::fs::write(ev.join(f), old).unwrap();
    }
    let readers: Vec<std::fs::File> = ["estimates.json", "summary.json", "roe.svg", "rte.png"]
        .iter()
        .map(|f| std::fs::File::open(ev.join(f)).unwrap())
        .collect();
    assert!(eval(&list, &ev, &[]).status.success());
    for mut r in readers {
        let mut s = String::new();
        r.read_to_string(&mut s).unwrap();
        assert_eq!(s, old);
    }
    // pairs --out
    let pairs_out = dir.path().join("rig.csv");
    std::fs::write(&pairs_out, old).unwrap();
    let seen = old_contents_after(&pairs_out, || {
        let o = relpose()
            .args(["pairs", "--rig", "--min-overlap", "0.5", "--format", "csv", "--out"])
            .arg(&pairs_out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    });
    assert_eq!(seen, old);
    assert!(!records::read_pairs(&pairs_out).unwrap().is_empty());
    assert!(temporaries(dir.path()).is_empty() && temporaries(&ev).is_empty());
}

#[test]
fn an_output_that_is_an_input_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let before = std::fs::read(&list).unwrap();
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    let link = dir.path().join("link.json");
    #[cfg(unix)]
    std::os::unix::fs::symlink(&list, &link).unwrap();
    #[cfg(not(unix))]
    std::fs::copy(&list, &link).unwrap();
    let mut spellings = vec![list.clone(), dir.path().join("sub/../pairs.json")];
    if cfg!(unix) {
        spellings.push(link);
    }
    for out in &spellings {
        let o = infer_list(&list, &["--out", out.to_str().unwrap()]);
        one_line_failure(&o, "is the pair list");
        assert_eq!(std::fs::read(&list).unwrap(), before, "{}", out.display());
    }
    // An image of the list.
    let image = dir.path().join("images/002.png");
    let o = infer_list(&list, &["--out", image.to_str().unwrap()]);
    one_line_failure(&o, "is the image");
    // Two images and --out one of them.
    let a = dir.path().join("images/000.png");
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(dir.path().join("images/001.png"))
        .arg("--out")
        .arg(dir.path().join("images/./000.png"))
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    one_line_failure(&o, "is the first image");
    image::open(&a).unwrap();
    // eval: the pair list or a --compare file inside --out-dir under an output's name.
    let ev = dir.path().join("ev");
    std::fs::create_dir(&ev).unwrap();
    let cmp = ev.join("estimates.json");
    records::write_estimates(&cmp, &oracle("sift", &list)).unwrap();
    let o = eval(&list, &ev, &["--compare", cmp.to_str().unwrap()]);
    one_line_failure(&o, "is the --compare file");
    assert_eq!(records::read_estimates(&cmp).unwrap()[0].method, "sift");
    let o = eval(&cmp, &ev, &[]);
    one_line_failure(&o, "is the pair list");
}

#[test]
fn unwritable_outputs_are_found_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    // An unreadable image: had the run started, it would stop on it.
    std::fs::write(dir.path().join("images/001.png"), b"broken").unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let under_file = file.join("out.json");
    let o = infer_list(&list, &["--out", under_file.to_str().unwrap()]);
    one_line_failure(&o, "--out");
    assert!(!stderr(&o).contains("001.png"), "{}", stderr(&o));
    // A folder is not a file.
    let o = infer_list(&list, &["--out", dir.path().join("images").to_str().unwrap()]);
    one_line_failure(&o, "is a folder");
    let o = eval(&list, &file.join("ev"), &[]);
    one_line_failure(&o, "--out-dir");
    assert!(!stderr(&o).contains("001.png"), "{}", stderr(&o));
    let o = relpose().args(["pairs", "--rig", "--out"]).arg(&under_file).output().unwrap();
    one_line_failure(&o, "--out");
}

/// Waits until process `pid` has a handler for SIGINT installed (Linux: /proc status SigCgt).
#[cfg(target_os = "linux")]
fn wait_for_sigint_handler(pid: u32) {
    for _ in 0..2000 {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let caught = status
            .lines()
            .find_map(|l| l.strip_prefix("SigCgt:"))
            .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
            .unwrap_or(0);
        if caught & (1 << (2 - 1)) != 0 {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    panic!("process {pid} never installed a SIGINT handler");
}

#[cfg(target_os = "linux")]
#[test]
fn ctrl_c_stops_long_runs_cleanly_with_130() {
    let dir = tempfile::tempdir().unwrap();
    // Enough uncached work (190 pairs of 320-pixel images) to be still running when signalled.
    let list = scene_sized(dir.path(), 20, 320, 240);
    let out = dir.path().join("est.json");
    let ev = dir.path().join("ev");
    std::fs::create_dir(&ev).unwrap();
    std::fs::write(&out, "previous").unwrap();
    std::fs::write(ev.join("estimates.json"), "previous").unwrap();
    let model = tiny_model();
    let commands: [Vec<&std::ffi::OsStr>; 2] = [
        vec!["infer".as_ref(), "--pairs".as_ref(), list.as_ref(), "--out".as_ref(), out.as_ref()],
        vec!["eval".as_ref(), "--pairs".as_ref(), list.as_ref(), "--out-dir".as_ref(), ev.as_ref()],
    ];
    for args in commands {
        let child = relpose()
            .args(&args)
            .args(["--no-cache", "--batch", "1", "--model"])
            .arg(&model)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for_sigint_handler(child.id());
        let kill = std::process::Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(130), "{args:?}: {:?} {err}", o.status);
        assert_eq!(err.trim(), "interrupted: stopped before the next batch; nothing was written");
        assert!(o.stdout.is_empty());
    }
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "previous");
    assert_eq!(std::fs::read_to_string(ev.join("estimates.json")).unwrap(), "previous");
    let names: Vec<_> = std::fs::read_dir(&ev).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    assert!(temporaries(dir.path()).is_empty());
}

#[cfg(unix)]
#[test]
fn out_onto_a_link_a_pipe_or_a_device_writes_through_it() {
    use std::os::unix::fs::FileTypeExt as _;
    let dir = tempfile::tempdir().unwrap();
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example/example_par.txt");
    let ex = example.to_str().unwrap();
    let run = |args: &[&str]| relpose().args(args).output().unwrap();
    // /dev/stdout (a link into /proc to the pipe the test reads): the pair list arrives there
    let o = run(&["pairs", ex, "--min-overlap", "0", "--out", "/dev/stdout"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(listed.as_array().unwrap().len(), 1);
    // a link to a file: the file gets the list, the link stays
    let real = dir.path().join("real.json");
    std::fs::write(&real, "old").unwrap();
    let link = dir.path().join("link.json");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let o = run(&["pairs", ex, "--min-overlap", "0", "--out", link.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(records::read_pairs(&real).unwrap().len(), 1);
    // /dev/null stays a character device
    let o = run(&["pairs", ex, "--min-overlap", "0", "--out", "/dev/null"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
}
