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

/// The larger real data beside the repository (`../shared/data`, or `RELPOSE_SHARED_DATA`).
fn shared_data(sub: &str) -> Option<PathBuf> {
    let root = std::env::var_os("RELPOSE_SHARED_DATA").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
        PathBuf::from,
    );
    let p = root.join(sub);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipped: {} is absent (set RELPOSE_SHARED_DATA)", p.display());
        None
    }
}

#[test]
fn depth_ranges_that_break_the_frusta_are_rejected() {
    // far 1e150 kept all 1176 pairs with overlap NaN; 1e308 and inf silently dropped them all.
    for far in ["1e150", "1e308", "inf", "NaN"] {
        let (ok, out, err) = relpose(&["pairs", "--rig", "--near", "1", "--far", far]);
        assert!(!ok && out.is_empty(), "{far}: {out}");
        assert!(err.contains("--near/--far") && err.contains("invalid"), "{far}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    let (ok, _, err) = relpose(&["pairs", "--rig", "--near", "0", "--far", "10"]);
    assert!(!ok && err.contains("0 < near < far"), "{err}");
    // A wide but sane range works, with finite overlaps.
    let (ok, out, err) = relpose(&["pairs", "--rig", "--near", "100", "--far", "1e6"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(
        v.as_array().unwrap().iter().all(|p| p["overlap"].as_f64().is_some_and(f64::is_finite))
    );
}

#[test]
fn pairs_without_baseline_are_counted_not_fatal() {
    // A view listed twice (the same camera centre), as dino0002 and dino0049 of the dino set.
    let dir = tempfile::tempdir().unwrap();
    let ring = test_data().join("dino_sparse_ring");
    let text = std::fs::read_to_string(ring.join("dinoSR_par.txt")).unwrap();
    let mut lines: Vec<String> = text.lines().skip(1).take(3).map(String::from).collect();
    lines.push(lines[0].clone());
    let absolute: Vec<String> =
        lines.iter().map(|l| format!("{}{}", ring.display(), "/".to_owned() + l)).collect();
    let par = dir.path().join("twice_par.txt");
    std::fs::write(&par, format!("4\n{}\n", absolute.join("\n"))).unwrap();
    let (ok, out, err) = relpose(&["pairs", par.to_str().unwrap(), "--min-overlap", "0"]);
    assert!(ok, "{err}");
    assert!(err.contains("left out 1 pair") && err.contains("dinoSR0001-dinoSR0001"), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let kept: Vec<(u64, u64)> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["index_a"].as_u64().unwrap(), p["index_b"].as_u64().unwrap()))
        .collect();
    assert!(!kept.contains(&(0, 3)) && !kept.is_empty(), "{kept:?}");
}

#[test]
fn real_dino_pairs_despite_shared_centres() {
    let Some(par) = shared_data("middlebury_dino/dino_par.txt") else { return };
    let (ok, out, err) = relpose(&["pairs", par.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(err.contains("left out") && err.contains("dino0002-dino0049"), "{err}");
    assert!(
        serde_json::from_str::<serde_json::Value>(&out).unwrap().as_array().unwrap().len() > 100
    );
}

#[test]
fn strecha_scenes_give_pairs() {
    let (ok, out, err) = relpose(&["pairs", test_data().join("strecha_mini").to_str().unwrap()]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 3, "{out}");
    assert_eq!(v[0]["size_a"], serde_json::json!([384, 256]));
    let Some(fountain) = shared_data("strecha/fountain-P11") else { return };
    let (ok, out, err) = relpose(&["pairs", fountain.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(err.contains("11 views"), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v.as_array().unwrap().len() >= 10, "{err}");
}

#[test]
fn huge_image_counts_are_errors_not_aborts() {
    let dir = tempfile::tempdir().unwrap();
    let par = dir.path().join("x_par.txt");
    std::fs::write(&par, "1000000000000000\na.png 1 0 0 0 1 0 0 0 1 1 0 0 0 1 0 0 0 1 0 0 0\n")
        .unwrap();
    let (ok, _, err) = relpose(&["pairs", par.to_str().unwrap()]);
    assert!(!ok && err.contains("announces 1000000000000000 images but 1 lines follow"), "{err}");
    assert!(!err.contains("panicked") && !err.contains("memory allocation"), "{err}");
}

#[test]
fn a_missing_dtu_calibration_names_the_flag_that_gives_it() {
    // The core says what is missing; the CLI adds how to give it.
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("Rectified").join("scan1");
    std::fs::create_dir_all(&scan).unwrap();
    let (ok, out, err) = relpose(&["pairs", "--dtu", scan.to_str().unwrap()]);
    assert!(!ok && out.is_empty(), "{out}");
    assert!(err.contains("no DTU calibration folder at"), "{err}");
    assert!(err.contains("(give it with --calib DIR)"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// The demo DTU scan shipped with the repository (49 real images, 400x300).
fn demo_scan() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/demo_scan/Rectified/scan1")
}

#[test]
fn retrieval_on_a_dataset_finds_overlapping_views() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("candidates.parquet");
    let scan = demo_scan();
    let (ok, _, err) = relpose(&[
        "pairs",
        "--dtu",
        scan.to_str().unwrap(),
        "--retrieval",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("49 images") && err.contains("exact search"), "{err}");
    let candidates = relpose_core::records::read_pairs(&out).unwrap();
    // Each image's 3 best, each unordered pair once: between 49*3/2 and 49*3 pairs.
    assert!((74..=147).contains(&candidates.len()), "{}", candidates.len());
    for p in &candidates {
        assert!(p.q.is_none() && p.t.is_none() && p.overlap.is_none(), "{p:?}");
        assert!(p.k_a.is_some() && p.k_b.is_some() && p.size_a == Some([400, 300]), "{p:?}");
        assert!(p.index_a < p.index_b);
    }
    // Against the ground truth: the retrieved pairs overlap far more than pairs at random.
    let truth = dir.path().join("truth.json");
    let (ok, _, err) = relpose(&[
        "pairs",
        "--dtu",
        scan.to_str().unwrap(),
        "--min-overlap",
        "0",
        "--out",
        truth.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let all = relpose_core::records::read_pairs(&truth).unwrap();
    let overlap = |a: Option<usize>, b: Option<usize>| {
        all.iter().find(|p| p.index_a == a && p.index_b == b).and_then(|p| p.overlap).unwrap_or(0.0)
    };
    // The top quarter of all pairs by overlap: random pairs land there a quarter of the time.
    let mut overlaps: Vec<f64> = all.iter().filter_map(|p| p.overlap).collect();
    overlaps.sort_by(f64::total_cmp);
    let q75 = overlaps[overlaps.len() * 3 / 4];
    let top = candidates.iter().filter(|p| overlap(p.index_a, p.index_b) >= q75).count();
    assert!(
        top as f64 >= 0.9 * candidates.len() as f64,
        "{top} of {} retrieved pairs have an overlap in the top quarter (>= {q75:.3})",
        candidates.len()
    );
}

#[test]
fn retrieval_on_an_image_folder_has_no_intrinsics() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("photos");
    std::fs::create_dir(&images).unwrap();
    for pos in ["001", "002", "003", "004"] {
        let name = format!("rect_{pos}_3_r5000.png");
        std::fs::copy(demo_scan().join(&name), images.join(&name)).unwrap();
    }
    std::fs::write(images.join("notes.txt"), "not an image").unwrap();
    let out = dir.path().join("candidates.csv");
    let (ok, _, err) = relpose(&[
        "pairs",
        "--images",
        images.to_str().unwrap(),
        "--retrieval",
        "1",
        "--exact-max",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("4 images") && err.contains("approximate search"), "{err}");
    let pairs = relpose_core::records::read_pairs(&out).unwrap();
    assert!((2..=4).contains(&pairs.len()), "{pairs:?}");
    for p in &pairs {
        assert!(p.k_a.is_none() && p.q.is_none() && p.size_b == Some([400, 300]), "{p:?}");
        assert!(p.id_a.as_deref().is_some_and(|id| id.starts_with("rect_0")), "{p:?}");
    }
    // --images needs --retrieval; K = 0 is refused.
    let (ok, _, err) = relpose(&["pairs", "--images", images.to_str().unwrap()]);
    assert!(!ok && err.contains("--retrieval"), "{err}");
    let (ok, _, err) =
        relpose(&["pairs", "--images", images.to_str().unwrap(), "--retrieval", "0"]);
    assert!(!ok && err.contains("K must be at least 1"), "{err}");
}
