//! End-to-end tests of `--method features|two-stage` and `--intrinsics` on real images: DTU
//! scan 24 at 384x384 with its calibration (tests/fixtures/data).
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};

use common::{relpose, stderr, stdout};

fn scan24() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/data/dtu_scan24_384")
}

/// The first `n` pairs of scan 24 with their ground truth and intrinsics, written to `dir`.
fn pair_list(dir: &Path, n: usize) -> PathBuf {
    let all = dir.join("all.json");
    let o = relpose()
        .arg("pairs")
        .arg(scan24().join("scan24_par.txt"))
        .args(["--min-overlap", "0.7", "--out"])
        .arg(&all)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let pairs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&all).unwrap()).unwrap();
    assert!(pairs.len() >= n && pairs[0]["k_a"].is_array(), "{}", pairs.len());
    let list = dir.join("pairs.json");
    std::fs::write(&list, serde_json::to_string(&pairs[..n]).unwrap()).unwrap();
    list
}

fn estimates(path: &Path) -> Vec<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn features_and_two_stage_on_real_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let list = pair_list(dir.path(), 4);
    for (method, name) in [("features", "features:xfeat"), ("two-stage", "two-stage:default")] {
        let out = dir.path().join(format!("{method}.json"));
        let o = relpose()
            .args(["infer", "--pairs"])
            .arg(&list)
            .arg("--images")
            .arg(scan24())
            .args(["--method", method, "--threads", "2", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{method}: {}", stderr(&o));
        let records = estimates(&out);
        assert_eq!(records.len(), 4);
        for r in &records {
            assert_eq!(r["method"], name);
            // neighbouring DTU views: XFeat matches give the pose to a few degrees
            assert_eq!(r["source"], "matches", "{r}");
            assert_eq!(r["intrinsics"], "pair_list", "{r}");
            let roe = r["roe_deg"].as_f64().unwrap();
            assert!(roe < 5.0, "{method}: ROE {roe}: {r}");
            let c = r["confidence"].as_f64().unwrap();
            assert!(c > 0.5 && c <= 1.0, "{r}");
            assert!(r["inliers"].as_u64().unwrap() >= 15);
        }
    }
    // the CNN alone: no source/confidence fields, as before
    let out = dir.path().join("cnn.json");
    let o = relpose()
        .args(["infer", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(scan24())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let cnn = estimates(&out);
    assert!(cnn[0].get("source").is_none() && cnn[0]["method"] == "cnn:default");
}

#[test]
fn eval_with_a_method_and_csv_columns() {
    let dir = tempfile::tempdir().unwrap();
    let list = pair_list(dir.path(), 3);
    let out_dir = dir.path().join("eval");
    let o = relpose()
        .args(["eval", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(scan24())
        .args(["--method", "two-stage", "--json", "--out-dir"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary[0]["method"], "two-stage:default", "{summary}");
    let records = estimates(&out_dir.join("estimates.json"));
    assert!(records.iter().all(|r| r["source"] == "matches"));
    // CSV output carries the three columns
    let csv = dir.path().join("e.csv");
    let o = relpose()
        .args(["infer", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(scan24())
        .args(["--method", "features", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    assert!(header.ends_with("time_ms,source,confidence,intrinsics"), "{header}");
    assert!(text.lines().nth(1).unwrap().ends_with(",pair_list"), "{text}");
}

#[test]
fn two_images_with_given_or_unknown_intrinsics() {
    let a = scan24().join("images/000000.png");
    let b = scan24().join("images/000001.png");
    // K of the 384x384 scan (scan24_par.txt, first line)
    let par = std::fs::read_to_string(scan24().join("scan24_par.txt")).unwrap();
    let k: Vec<f64> = par
        .lines()
        .nth(1)
        .unwrap()
        .split_whitespace()
        .skip(1)
        .take(9)
        .map(|v| v.parse().unwrap())
        .collect();
    let given = format!("{},{},{},{}", k[0], k[4], k[2], k[5]);
    let o = relpose()
        .arg("infer")
        .arg(&a)
        .arg(&b)
        .args(["--method", "features", "--intrinsics", &given, "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((v["source"].as_str(), v["intrinsics"].as_str()), (Some("matches"), Some("given")));
    // without intrinsics: the shared-focal solver, said in the text output
    let o =
        relpose().arg("infer").arg(&a).arg(&b).args(["--method", "two-stage"]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("source:") && text.contains("intrinsics shared_focal"), "{text}");
    // bad flags are one sentence
    for (flag, needle) in [
        (vec!["--intrinsics", "500,500,1"], "four numbers"),
        (vec!["--intrinsics=-5,500,1,2"], "positive"),
        (vec!["--method", "sift"], "cnn, features or two-stage"),
    ] {
        let o = relpose().arg("infer").arg(&a).arg(&b).args(&flag).output().unwrap();
        assert!(!o.status.success());
        assert!(stderr(&o).contains(needle), "{flag:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
    }
}
