//! End-to-end tests of the one output grammar of `relpose infer` (eval's is in
//! eval_pictures.rs, pairs' in limits.rs): `--format json|csv|parquet|text`, an `--out`
//! extension that names another format refused before any work, results alone on stdout.
//! On the tiny fixture model; they need ONNX Runtime, as infer_eval.rs.

use std::path::Path;
use std::process::Output;

use crate::common::{relpose, scene, stderr, stdout, tiny_model};

fn infer(args: &[&std::ffi::OsStr]) -> Output {
    relpose()
        .args(["infer", "--method", "cnn", "--model"])
        .arg(tiny_model())
        .args(args)
        .output()
        .unwrap()
}

fn os(s: &str) -> &std::ffi::OsStr {
    s.as_ref()
}

#[test]
fn a_pair_list_is_printed_in_each_format() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let pairs = [os("--pairs"), list.as_os_str()];
    let with = |format: &str| infer(&[&pairs[..], &[os("--format"), os(format)]].concat());
    // json, the default, as before.
    let default = infer(&pairs);
    assert!(default.status.success(), "{}", stderr(&default));
    let json: serde_json::Value = serde_json::from_slice(&with("json").stdout).unwrap();
    let records: serde_json::Value = serde_json::from_slice(&default.stdout).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 3);
    assert_eq!(json[0]["method"], records[0]["method"]);
    // csv: a header and a row a pair; parquet: the file's bytes.
    let csv = stdout(&with("csv"));
    assert!(csv.starts_with("method,id_a,id_b,"), "{csv}");
    assert_eq!(csv.lines().count(), 4);
    let parquet = with("parquet").stdout;
    assert!(parquet.starts_with(b"PAR1") && parquet.ends_with(b"PAR1"));
    let file = dir.path().join("from-stdout.parquet");
    std::fs::write(&file, &parquet).unwrap();
    assert_eq!(relpose_core::records::read_estimates(&file).unwrap().len(), 3);
    // text: a table to read, one line a pair under its header; the timing line on stderr.
    let o = with("text");
    let text = stdout(&o);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "{text}");
    assert!(lines[0].starts_with("image_a") && lines[0].ends_with("confidence  inliers"));
    assert!(lines[1].starts_with("images/000.png  images/001.png  "), "{text}");
    assert!(!text.contains("pairs/s") && stderr(&o).contains("pairs/s"));
}

#[test]
fn out_takes_the_format_given_or_its_extension_and_refuses_a_disagreement() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let run = |out: &Path, format: Option<&str>| {
        let mut args = vec![os("--pairs"), list.as_os_str(), os("--out"), out.as_os_str()];
        if let Some(f) = format {
            args.extend([os("--format"), os(f)]);
        }
        infer(&args)
    };
    // The extension names the format, or agrees with the one given.
    for (name, format) in [("e.csv", None), ("f.csv", Some("csv")), ("g.parquet", None)] {
        let out = dir.path().join(name);
        let o = run(&out, format);
        assert!(o.status.success() && o.stdout.is_empty(), "{name}: {}", stderr(&o));
        assert_eq!(relpose_core::records::read_estimates(&out).unwrap().len(), 3);
    }
    // A path without an extension takes the format given.
    let bare = dir.path().join("estimates");
    assert!(run(&bare, Some("csv")).status.success());
    assert!(std::fs::read_to_string(&bare).unwrap().starts_with("method,"));
    // Disagreements, and text (for reading) into a file: exit code 1 before any work.
    for (name, format, says) in [
        ("h.json", "csv", "--format csv and --out"),
        ("i.csv", "parquet", "--format parquet and --out"),
        ("j.csv", "text", "--format text and --out"),
        ("k", "text", "--format text prints a table"),
    ] {
        let out = dir.path().join(name);
        let o = run(&out, Some(format));
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{name}: {}", stderr(&o));
        assert!(!stderr(&o).contains("pairs/s"), "the model ran: {}", stderr(&o));
        assert!(!out.exists() && o.stdout.is_empty());
    }
}

#[test]
fn two_images_print_text_json_or_the_record() {
    let dir = tempfile::tempdir().unwrap();
    scene(dir.path(), 2);
    let (a, b) = (dir.path().join("images/000.png"), dir.path().join("images/001.png"));
    let two = [a.as_os_str(), b.as_os_str()];
    let with = |more: &[&str]| {
        infer(&[&two[..], &more.iter().map(|s| os(s)).collect::<Vec<_>>()].concat())
    };
    let text = stdout(&with(&["--format", "text"]));
    assert!(text.starts_with("q (w, x, y, z):"), "{text}");
    assert_eq!(text, stdout(&with(&[])));
    // json and its alias --json print the same object.
    let json: serde_json::Value =
        serde_json::from_slice(&with(&["--format", "json"]).stdout).unwrap();
    let alias: serde_json::Value = serde_json::from_slice(&with(&["--json"]).stdout).unwrap();
    assert_eq!(json["method"], "cnn:tiny_model");
    assert_eq!(
        json.as_object().unwrap().keys().collect::<Vec<_>>(),
        alias.as_object().unwrap().keys().collect::<Vec<_>>()
    );
    assert_eq!(json["q"], alias["q"]);
    // csv: the record, as a pair list's.
    let csv = stdout(&with(&["--format", "csv"]));
    assert!(csv.starts_with("method,") && csv.lines().count() == 2, "{csv}");
    // --out beside the printed pose, its extension agreeing with a records format given.
    let out = dir.path().join("e.json");
    let o = with(&["--format", "json", "--out", out.to_str().unwrap()]);
    assert!(o.status.success() && out.is_file(), "{}", stderr(&o));
    let csv_out = dir.path().join("e.csv");
    let o = with(&["--format", "json", "--out", csv_out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--format json and --out"), "{}", stderr(&o));
    assert!(!csv_out.exists());
    let o = with(&["--out", csv_out.to_str().unwrap()]);
    assert!(o.status.success() && stdout(&o).starts_with("q (w, x, y, z):"));
    assert!(csv_out.is_file());
    // The alias and a format together: a usage error.
    assert_eq!(with(&["--json", "--format", "text"]).status.code(), Some(2));
}
