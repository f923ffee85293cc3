#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
//! End-to-end tests of `relpose pairs` on the real DTU rig and Middlebury data.

use std::path::PathBuf;
use std::process::Command;

/// The small real sets copied into the repository (`tests/fixtures/data`).
fn test_data() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/data");
    assert!(p.is_dir(), "test fixtures missing at {}", p.display());
    p
}

fn relpose(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_relpose")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn dtu_rig_pairs_as_json() {
    let rig = test_data().join("dtu_calibration/cal18");
    let (ok, out, err) = relpose(&[
        "pairs",
        "--rig",
        rig.to_str().unwrap(),
        "--positions",
        "49",
        "--min-overlap",
        "0",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let pairs = v.as_array().unwrap();
    assert_eq!(pairs.len(), 1176);
    let p = &pairs[0];
    assert_eq!(p["id_a"], "001");
    assert_eq!(p["id_b"], "002");
    let t: Vec<f64> = p["t"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!((t.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    assert!(p["q"][0].as_f64().unwrap() >= 0.0);
    // The rig shipped with relpose gives the same pairs.
    let (ok, bundled, err) =
        relpose(&["pairs", "--rig", "--positions", "49", "--min-overlap", "0"]);
    assert!(ok, "{err}");
    assert_eq!(bundled.replace("dtu-rig-49", ""), out.replace("dtu-rig-49", ""));
}

#[test]
fn middlebury_pairs_as_csv_to_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pairs.csv");
    let par = test_data().join("dtu_scan24_384/scan24_par.txt");
    let (ok, _, err) = relpose(&[
        "pairs",
        par.to_str().unwrap(),
        "--format",
        "csv",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("scene,index_a,index_b"));
    assert!(lines.count() > 100);
    assert!(err.contains("49 views"), "{err}");
}

#[test]
fn bad_inputs_give_one_sentence_and_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    // Empty folder: auto-detection lists what it looked for.
    let (ok, _, err) = relpose(&["pairs", dir.path().to_str().unwrap()]);
    assert!(!ok);
    assert!(err.starts_with("error: ") && err.contains("looked for"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // A position file with 11 numbers.
    let cal = dir.path().join("cal18");
    std::fs::create_dir(&cal).unwrap();
    std::fs::write(cal.join("pos_001.txt"), "1 2 3 4\n5 6 7 8\n9 10 11\n").unwrap();
    let (ok, _, err) = relpose(&["pairs", "--rig", cal.to_str().unwrap(), "--positions", "1"]);
    assert!(!ok);
    assert!(err.contains("pos_001.txt:3") && err.contains("expected 4"), "{err}");
    assert!(!err.contains("panicked"));
    // Missing file.
    let (ok, _, err) = relpose(&["pairs", "--middlebury", "/nonexistent/x_par.txt"]);
    assert!(!ok && err.contains("/nonexistent/x_par.txt"), "{err}");
    // Invalid threshold.
    let rig = test_data().join("dtu_calibration/cal18");
    let (ok, _, err) = relpose(&["pairs", "--rig", rig.to_str().unwrap(), "--min-overlap", "2"]);
    assert!(!ok && err.contains("not in [0, 1]"), "{err}");
}

#[test]
fn csv_pair_lists_are_read_back_by_eval() {
    // The CSV that `relpose pairs` writes is the CSV that `relpose eval` reads.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pairs.csv");
    let (ok, _, err) = relpose(&[
        "pairs",
        "--rig",
        "--positions",
        "5",
        "--min-overlap",
        "0",
        "--format",
        "csv",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let back = relpose_core::records::read_pairs(&out).unwrap();
    assert_eq!(back.len(), 10);
    assert_eq!(back[0].size_a, Some([1600, 1200]));
    assert!(back[0].k_a.is_some() && back[0].q.is_some() && back[0].overlap.is_some());
}

#[test]
fn demo_scan_is_found_without_naming_the_light() {
    let scan =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/demo_scan/Rectified/scan1");
    let (ok, out, err) = relpose(&["pairs", scan.to_str().unwrap()]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(!v.as_array().unwrap().is_empty());
    assert!(v[0]["image_a"].as_str().unwrap().ends_with("rect_001_3_r5000.png"));
    assert_eq!(v[0]["size_a"], serde_json::json!([400, 300]));
}
