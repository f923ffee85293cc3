//! End-to-end tests of `relpose pairs` on a real COLMAP model (pycolmap's reconstruction of
//! three Strecha fountain-P11 views, tests/fixtures/data/colmap_strecha).

use std::path::PathBuf;

use crate::common::{relpose, stderr, stdout};

fn project() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/data/colmap_strecha")
}

fn pairs(args: &[&str]) -> (Vec<serde_json::Value>, String) {
    let out = relpose().arg("pairs").args(args).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    (v.as_array().unwrap().clone(), stderr(&out))
}

#[test]
fn project_text_and_binary_models_give_the_same_pairs() {
    let root = project();
    let (auto, err) = pairs(&[root.to_str().unwrap(), "--min-overlap", "0"]);
    assert_eq!(auto.len(), 3, "{err}");
    assert!(
        err.contains("3 of 3 views have lens distortion") && err.contains("SIMPLE_RADIAL"),
        "{err}"
    );
    assert!(err.contains("frustum overlap"), "{err}");
    assert_eq!(auto[0]["id_a"], "0000");
    assert!(auto[0]["image_a"].as_str().unwrap().ends_with("0000.jpg"));
    let text = root.join("sparse/0");
    let bin = root.join("sparse/1");
    let (t, _) = pairs(&["--colmap", text.to_str().unwrap(), "--min-overlap", "0"]);
    let (b, _) = pairs(&["--colmap", bin.to_str().unwrap(), "--min-overlap", "0"]);
    assert_eq!(t, auto);
    assert_eq!(b, auto);
}

#[test]
fn covisibility_overlap() {
    let root = project();
    let (cov, err) = pairs(&[root.to_str().unwrap(), "--covisibility", "--min-overlap", "0"]);
    assert!(err.contains("co-visibility overlap >= 0"), "{err}");
    assert_eq!(cov.len(), 3);
    for p in &cov {
        let o = p["overlap"].as_f64().unwrap();
        assert!(o > 0.0 && o <= 1.0, "{o}");
    }
    // Most tracks span all three views; the threshold keeps exactly the pairs at or above it.
    let (strict, _) = pairs(&[root.to_str().unwrap(), "--covisibility", "--min-overlap", "1"]);
    assert_eq!(strict.len(), cov.iter().filter(|p| p["overlap"] == 1.0).count());
}

#[test]
fn covisibility_needs_a_colmap_model() {
    let dino = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/data/dino_sparse_ring");
    let out = relpose().args(["pairs", dino.to_str().unwrap(), "--covisibility"]).output().unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("--covisibility needs a COLMAP model"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn a_broken_model_is_one_sentence_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let src = project().join("sparse/0");
    for f in ["cameras.txt", "images.txt", "points3D.txt"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    let cams = dir.path().join("cameras.txt");
    let text =
        std::fs::read_to_string(&cams).unwrap().replace("SIMPLE_RADIAL 384", "SIMPLE_RADIAL -384");
    std::fs::write(&cams, text).unwrap();
    let out = relpose().args(["pairs", dir.path().to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(err.contains("cameras.txt:4") && err.contains("'-384'"), "{err}");
}

#[test]
fn export_two_view_geometries() {
    let dir = tempfile::tempdir().unwrap();
    let root = project();
    let list = dir.path().join("pairs.json");
    let out = relpose()
        .args(["pairs", root.to_str().unwrap(), "--min-overlap", "0", "--out"])
        .arg(&list)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    // Estimates: the ground truth of two pairs, and one failure.
    let pairs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&list).unwrap()).unwrap();
    let records: Vec<serde_json::Value> = pairs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let ok = i < 2;
            serde_json::json!({
                "method": "gt", "id_a": p["id_a"], "id_b": p["id_b"],
                "image_a": p["image_a"], "image_b": p["image_b"],
                "q": if ok { p["q"].clone() } else { serde_json::Value::Null },
                "t": if ok { p["t"].clone() } else { serde_json::Value::Null },
                "failed": !ok, "inliers": 42, "time_ms": 1.0,
            })
        })
        .collect();
    let estimates = dir.path().join("estimates.json");
    std::fs::write(&estimates, serde_json::to_string(&records).unwrap()).unwrap();
    let geoms = dir.path().join("two_view_geometries.txt");
    let run = |extra: &[&str]| {
        relpose()
            .args(["export-colmap", "--estimates"])
            .arg(&estimates)
            .arg("--out")
            .arg(&geoms)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&["--pairs", list.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("2 two-view geometries (2 with F), 1 failed"),
        "{}",
        stderr(&out)
    );
    let text = std::fs::read_to_string(&geoms).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(lines.len(), 2);
    assert!(lines[0].starts_with("0000.jpg 0001.jpg 2 42 "), "{}", lines[0]);
    assert!(!lines[0].contains("nan"));
    // Without the pair list there is no K, so no F.
    let out = run(&[]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(std::fs::read_to_string(&geoms).unwrap().contains("nan"));
    // The output may not be an input.
    let out = relpose()
        .args(["export-colmap", "--estimates"])
        .arg(&estimates)
        .arg("--out")
        .arg(&estimates)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn export_colmap_writes_a_database_of_the_pairs_matches() {
    let dir = tempfile::tempdir().unwrap();
    let list = dir.path().join("pairs.json");
    let out = relpose()
        .args(["pairs", project().to_str().unwrap(), "--min-overlap", "0", "--out"])
        .arg(&list)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let db = dir.path().join("database.db");
    let out = relpose()
        .args(["export-colmap", "--pairs", list.to_str().unwrap(), "--out"])
        .arg(&db)
        .args(["--image-root", project().join("images").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("3 images (3 with known intrinsics), 3 pairs with matches"),
        "{}",
        stderr(&out)
    );
    let conn = rusqlite::Connection::open(&db).unwrap();
    let count = |table: &str| -> i64 {
        conn.query_row(&format!("SELECT count(*) FROM {table}"), [], |r| r.get(0)).unwrap()
    };
    assert_eq!([count("images"), count("cameras"), count("frames")], [3, 3, 3]);
    let names: Vec<String> = conn
        .prepare("SELECT name FROM images ORDER BY image_id")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(names, ["0000.jpg", "0001.jpg", "0002.jpg"]);
    // every pair calibrated (the model's K), with inliers among its matches
    let rows: Vec<(i64, i64, i64)> = conn
        .prepare(
            "SELECT g.config, g.rows, m.rows FROM two_view_geometries g JOIN matches m \
             ON g.pair_id = m.pair_id",
        )
        .unwrap()
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|&(config, inl, n)| config == 2 && inl >= 30 && inl <= n), "{rows:?}");
}

#[test]
fn export_colmap_refuses_what_a_database_cannot_hold() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("database.db");
    let fails = |args: &[&str], message: &str| {
        let out = relpose().arg("export-colmap").args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(message), "{args:?}: {}", stderr(&out));
    };
    let db = db.to_str().unwrap();
    fails(&["--estimates", "e.json", "--out", db], "records do not hold");
    fails(&["--out", db], "give --pairs FILE");
    fails(&["--pairs", "p.json", "--format", "text", "--out", db], "name different formats");
    fails(&["--out", "g.txt"], "--estimates FILE");
    assert!(!std::path::Path::new(db).exists());
}
