//! End-to-end tests of `--method features|two-stage` and `--intrinsics` on real images: DTU
//! scan 24 at 384x384 with its calibration (tests/fixtures/data).

use std::path::{Path, PathBuf};

use crate::common::{relpose, stderr, stdout};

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
    // the CNN alone: no source, and the confidence fitted for it (low: a prior, not an answer)
    let out = dir.path().join("cnn.json");
    let o = relpose()
        .args(["infer", "--method", "cnn", "--pairs"])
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
    let c = cnn[0]["confidence"].as_f64().unwrap();
    assert!(c > 0.0 && c < 0.5 && cnn.iter().all(|r| r["confidence"] == c), "{cnn:?}");
}

#[test]
fn unsure_poses_compete_with_the_cnn_by_confidence() {
    let dir = tempfile::tempdir().unwrap();
    let list = pair_list(dir.path(), 2);
    let run = |name: &str, flags: &[&str]| {
        let out = dir.path().join(name);
        let o = relpose()
            .args(["infer", "--pairs"])
            .arg(&list)
            .arg("--images")
            .arg(scan24())
            .args(flags)
            .args(["--threads", "2", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        estimates(&out)
    };
    // more inliers asked for than any pose has: every pair gets the CNN's pose
    let cnn = run("cnn.json", &["--min-inliers", "1000000"]);
    for r in &cnn {
        assert_eq!((r["source"].as_str(), r["failed"].as_bool()), (Some("cnn"), Some(false)));
    }
    let cnn_confidence = cnn[0]["confidence"].as_f64().unwrap();
    // no pose can have a mean LighterGlue probability of 1: none is trusted outright, and
    // each is kept only where its confidence is higher than the CNN's (these neighbours'
    // poses are: before, every one was handed to the CNN)
    let strict = run("strict.json", &["--min-match-score", "1"]);
    assert!(strict.iter().any(|r| r["source"] == "matches"), "{strict:?}");
    for r in &strict {
        let confidence = r["confidence"].as_f64().unwrap();
        match r["source"].as_str() {
            Some("matches") => assert!(confidence > cnn_confidence, "{r}"),
            _ => assert_eq!((r["source"].as_str(), confidence), (Some("cnn"), cnn_confidence)),
        }
    }
    let o = relpose()
        .args(["infer", "--pairs"])
        .arg(&list)
        .args(["--min-match-score", "1.5", "--out"])
        .arg(dir.path().join("bad.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("probability in [0, 1]"), "{}", stderr(&o));
    let o = relpose()
        .args(["infer", "--pairs"])
        .arg(&list)
        .args(["--feature-max-side", "16", "--out"])
        .arg(dir.path().join("bad.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("at least 32 pixels"), "{}", stderr(&o));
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
    assert!(
        header.ends_with(
            "degeneracy,matches,match_score,cnn_deg,parallax_deg,rotation_sigma_deg,translation_sigma_deg"
        ),
        "{header}"
    );
    let cells: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
    let columns: Vec<&str> = header.split(',').collect();
    let cell = |name: &str| cells[columns.iter().position(|c| *c == name).unwrap()];
    assert_eq!(cell("intrinsics"), "pair_list", "{text}");
    assert!(["none", "planar"].contains(&cell("degeneracy")), "{text}");
    // the K used: the pair list's, 3x3 row-major
    assert_eq!((cell("k_a_6"), cell("k_a_7"), cell("k_a_8")), ("0", "0", "1"), "{text}");
    assert!((cell("k_a_0").parse::<f64>().unwrap() - 925.5).abs() < 0.1, "{text}");
    // features: the matches and their LighterGlue score, no CNN to compare with
    let count = |name: &str| cell(name).parse::<u64>().unwrap();
    assert!(count("matches") >= count("inliers"), "{text}");
    assert!((0.0..=1.0).contains(&cell("match_score").parse::<f64>().unwrap()), "{text}");
    assert_eq!(cell("cnn_deg"), "", "{text}");
    assert!(cell("parallax_deg").parse::<f64>().unwrap() > 0.0, "{text}");
    let sigmas =
        ["rotation_sigma_deg", "translation_sigma_deg"].map(|c| cell(c).parse::<f64>().unwrap());
    assert!(sigmas.iter().all(|s| (0.0..10.0).contains(s)), "{text}");
}

/// The bundled demo pair (DTU positions 1 and 11, the robot arm looking at the object: the
/// optical axes meet, so the matches do not determine a focal length) without its K, by the
/// default method: the shared-focal solver alone reversed its translation (177.6 degrees
/// off); two-stage lets the CNN choose among the focal lengths the matches support.
#[test]
fn the_default_method_solves_the_demo_pair_without_intrinsics() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example");
    let dir = tempfile::tempdir().unwrap();
    let list = dir.path().join("pairs.json");
    let o = relpose()
        .arg("pairs")
        .arg(example.join("example_par.txt"))
        .args(["--min-overlap", "0", "--out"])
        .arg(&list)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mut pairs = estimates(&list);
    for p in &mut pairs {
        let p = p.as_object_mut().unwrap();
        p.remove("k_a");
        p.remove("k_b");
    }
    std::fs::write(&list, serde_json::to_string(&pairs).unwrap()).unwrap();
    let out = dir.path().join("eval");
    let o = relpose()
        .args(["eval", "--no-exif", "--pairs"])
        .arg(&list)
        .arg("--out-dir")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let r = &estimates(&out.join("estimates.json"))[0];
    assert_eq!(r["method"], "two-stage:default", "{r}");
    assert_eq!(
        (r["source"].as_str(), r["intrinsics"].as_str()),
        (Some("matches"), Some("cnn_focal"))
    );
    // 5.6 / 3.4 degrees on 2026-12-15; with K (the pair list's) 0.1 / 1.1
    let (roe, rte) = (r["roe_deg"].as_f64().unwrap(), r["rte_deg"].as_f64().unwrap());
    assert!(roe < 8.0 && rte < 10.0, "ROE {roe} RTE {rte}");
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
    let dir = tempfile::tempdir().unwrap();
    let picture = dir.path().join("matches.png");
    let o = relpose()
        .arg("infer")
        .arg(&a)
        .arg(&b)
        .args(["--method", "features", "--intrinsics", &given, "--json", "--draw"])
        .arg(&picture)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("without intrinsics"), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((v["source"].as_str(), v["intrinsics"].as_str()), (Some("matches"), Some("given")));
    // the K used is reported, 3x3 row-major as in pair lists
    let used: Vec<f64> = serde_json::from_value(v["k_a"].clone()).unwrap();
    assert_eq!(used, [k[0], 0.0, k[2], 0.0, k[4], k[5], 0.0, 0.0, 1.0]);
    // the picture: both 384x384 images side by side (8 px apart) over a 52 px caption
    let drawn = image::open(&picture).unwrap();
    assert_eq!((drawn.width(), drawn.height()), (384 + 8 + 384, 384 + 52));
    // a picture path that is no PNG, or beside a pair list, is refused before any work
    let o = relpose().arg("infer").arg(&a).arg(&b).args(["--draw", "m.jpg"]).output().unwrap();
    assert!(!o.status.success() && stderr(&o).contains(".png"), "{}", stderr(&o));
    let o = relpose().args(["infer", "--pairs", "p.json", "--draw", "m.png"]).output().unwrap();
    assert!(!o.status.success() && stderr(&o).contains("--draw"), "{}", stderr(&o));
    // without intrinsics (and without --method: two-stage): the focal length from the
    // matches, or chosen by the CNN where they do not fix it, said in the text output
    let o = relpose().arg("infer").arg(&a).arg(&b).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("source:")
            && (text.contains("intrinsics shared_focal") || text.contains("intrinsics cnn_focal")),
        "{text}"
    );
    // ... and the unreliable focal length is said on stderr (not with K given, above)
    assert!(stderr(&o).contains("1 of 1 poses were solved without intrinsics"), "{}", stderr(&o));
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

/// `pair_list` without `k_a` / `k_b`, and the K of each image by file name, stated for an
/// image twice the stored size (`width`/`height` 768 unless `size` says otherwise).
fn list_without_k(dir: &Path, n: usize, size: &str) -> (PathBuf, PathBuf) {
    let list = pair_list(dir, n);
    let mut pairs = estimates(&list);
    let mut rows = vec!["image,fx,fy,cx,cy,width,height".to_owned()];
    for p in &mut pairs {
        for side in ["a", "b"] {
            let k: Vec<f64> = serde_json::from_value(p[format!("k_{side}")].take()).unwrap();
            let name = Path::new(p[format!("image_{side}")].as_str().unwrap())
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            let row = format!(
                "{name},{},{},{},{},{size}",
                2.0 * k[0],
                2.0 * k[4],
                2.0 * k[2] + 0.5,
                2.0 * k[5] + 0.5
            );
            if !rows.iter().any(|r| r.starts_with(&format!("{name},"))) {
                rows.push(row);
            }
        }
    }
    std::fs::write(&list, serde_json::to_string(&pairs).unwrap()).unwrap();
    let file = dir.join("k.csv");
    std::fs::write(&file, rows.join("\n") + "\n").unwrap();
    (list, file)
}

#[test]
fn an_intrinsics_file_is_rescaled_or_refused_and_keep_going_lists_the_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let (list, file) = list_without_k(dir.path(), 3, "768,768");
    let out = dir.path().join("est.json");
    let run = |extra: &[&str], file: &Path| {
        relpose()
            .args(["infer", "--pairs"])
            .arg(&list)
            .arg("--images")
            .arg(scan24())
            .args(["--method", "features", "--threads", "2", "--intrinsics-file"])
            .arg(file)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[], &file);
    assert!(o.status.success(), "{}", stderr(&o));
    for r in &estimates(&out) {
        // K for 768x768 rescaled to the stored 384x384: as good as the pair list's K
        assert_eq!(
            (r["intrinsics"].as_str(), r["source"].as_str()),
            (Some("file"), Some("matches"))
        );
        assert!(r["roe_deg"].as_f64().unwrap() < 5.0, "{r}");
    }
    // K for a crop (768x500) is refused, naming the image and both sizes
    let text = std::fs::read_to_string(&file).unwrap().replacen("768,768", "768,500", 1);
    let cropped = dir.path().join("crop.csv");
    std::fs::write(&cropped, text).unwrap();
    std::fs::remove_file(&out).unwrap();
    let o = run(&[], &cropped);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("768x500") && stderr(&o).contains("384x384"), "{}", stderr(&o));
    assert!(!out.exists(), "nothing is written after an error");
    // --keep-going: the other pairs are estimated, the failed ones listed, exit code 3
    let o = run(&["--keep-going"], &cropped);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("pairs have no estimate:") && err.contains("not a resize"), "{err}");
    assert!(err.contains("pair 1 (") && err.contains("of the 3 pairs failed"), "{err}");
    let cropped_image = std::fs::read_to_string(&cropped).unwrap();
    let cropped_image = cropped_image.lines().nth(1).unwrap().split(',').next().unwrap();
    for r in &estimates(&out) {
        let uses = [&r["image_a"], &r["image_b"]]
            .iter()
            .any(|i| i.as_str().unwrap().ends_with(cropped_image));
        assert_eq!(r["failed"], uses, "{r}");
    }
}

#[test]
fn an_intrinsics_file_that_names_none_of_the_images_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let (list, _) = list_without_k(dir.path(), 2, "384,384");
    let file = dir.path().join("other.csv");
    std::fs::write(&file, "image,fx,fy,cx,cy\nIMG_0001.JPG,500,500,191.5,191.5\n").unwrap();
    let o = relpose()
        .args(["infer", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(scan24())
        .args(["--method", "cnn", "--intrinsics-file"])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("other.csv: none of its 1 entries") && err.contains("IMG_0001.JPG"),
        "{err}"
    );
}

#[test]
fn exif_focal_lengths_reach_the_records() {
    // the committed EXIF fixtures (tests/fixtures/exif/make_exif_fixtures.py): smooth 64x48
    // gradients, so XFeat finds no pose; the failed-pair list says which intrinsics it used
    let exif = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/exif");
    let dir = tempfile::tempdir().unwrap();
    let list = dir.path().join("pairs.json");
    let pairs = serde_json::json!([
        {"image_a": "focal35.jpg", "image_b": "focal_plane.jpg"},
        {"image_a": "focal35.jpg", "image_b": "corrupt.jpg"},
    ]);
    std::fs::write(&list, pairs.to_string()).unwrap();
    let o = relpose()
        .args(["infer", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(&exif)
        .args(["--method", "features", "--threads", "1", "--keep-going", "--min-inliers", "30"])
        .output()
        .unwrap();
    // (--min-inliers 30: features returns its best pose, however weak, unless asked not to)
    // no input error: the method finding no pose is not a failure of the run
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("(focal35.jpg, focal_plane.jpg): no pose") && err.contains("intrinsics exif"),
        "{err}"
    );
    // the corrupt EXIF is ignored: that pair has no K (the focal lengths the matches
    // support, the long side preferred without a CNN)
    assert!(
        err.contains("(focal35.jpg, corrupt.jpg): no pose")
            && err.contains("intrinsics prior_focal"),
        "{err}"
    );
    // no pose was solved, so none was solved without intrinsics
    assert!(!err.contains("solved without intrinsics"), "{err}");
}

#[test]
fn per_image_intrinsics_and_compared_methods() {
    let a = scan24().join("images/000000.png");
    let b = scan24().join("images/000001.png");
    let dir = tempfile::tempdir().unwrap();
    let list = pair_list(dir.path(), 2);
    let k: Vec<f64> = serde_json::from_value(estimates(&list)[0]["k_a"].clone()).unwrap();
    let given = format!("{},{},{},{}", k[0], k[4], k[2], k[5]);
    let json = |args: &[&str]| -> serde_json::Value {
        let o = relpose().arg("infer").arg(&a).arg(&b).args(args).arg("--json").output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let v = json(&["--method", "two-stage", "--intrinsics-a", &given, "--intrinsics-b", &given]);
    assert_eq!(v["intrinsics"], "given", "{v}");
    // only one image's K: the shared-focal solver
    let v = json(&["--method", "features", "--intrinsics-a", &given, "--no-exif"]);
    let unknown = ["shared_focal", "prior_focal"];
    assert!(unknown.contains(&v["intrinsics"].as_str().unwrap()), "{v}");
    // --intrinsics-a is for two images, not a pair list
    let o = relpose()
        .args(["infer", "--method", "cnn", "--pairs"])
        .arg(&list)
        .args(["--intrinsics-a", &given])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // eval runs other methods of relpose beside --method
    let out_dir = dir.path().join("eval");
    let o = relpose()
        .args(["eval", "--method", "cnn", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(scan24())
        .args(["--compare-method", "features", "--compare-method", "two-stage", "--json"])
        .arg("--out-dir")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<&str> =
        summary.as_array().unwrap().iter().map(|m| m["method"].as_str().unwrap()).collect();
    assert_eq!(names, ["cnn:default", "features:xfeat", "two-stage:default"]);
    for file in ["estimates.json", "estimates-features.json", "estimates-two-stage.json"] {
        assert_eq!(estimates(&out_dir.join(file)).len(), 2, "{file}");
    }
}

/// Images below XFeat's 32-pixel cell: two-stage (the default) gives the CNN's pose and says
/// so, `features` fails with one sentence naming the size.
#[test]
fn two_stage_falls_back_to_the_cnn_on_images_too_small_for_xfeat() {
    let dir = tempfile::tempdir().unwrap();
    let paths: Vec<PathBuf> = (0..2u32)
        .map(|i| {
            let p = dir.path().join(format!("tiny{i}.png"));
            image::RgbImage::from_fn(24, 20, |x, y| {
                image::Rgb([(x * 9 + i * 40) as u8, (y * 11) as u8, 90])
            })
            .save(&p)
            .unwrap();
            p
        })
        .collect();
    let o = relpose().arg("infer").args(&paths).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["source"].as_str(), v["intrinsics"].as_str()),
        (Some("cnn"), Some("none")),
        "{v}"
    );
    assert!(v["q"].is_array(), "{v}");
    // and in a pair list
    let list = dir.path().join("pairs.json");
    let pairs = serde_json::json!([{"image_a": "tiny0.png", "image_b": "tiny1.png"}]);
    std::fs::write(&list, pairs.to_string()).unwrap();
    let out = dir.path().join("out.json");
    let o =
        relpose().args(["infer", "--pairs"]).arg(&list).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(estimates(&out)[0]["source"], "cnn");
    // features has no fallback: without --keep-going the run stops, naming the image
    let o = relpose()
        .args(["infer", "--method", "features", "--pairs"])
        .arg(&list)
        .arg("--out")
        .arg(dir.path().join("features.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("tiny0.png") && stderr(&o).contains("too small"), "{}", stderr(&o));
    let o = relpose().arg("infer").args(&paths).args(["--method", "features"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("24x20 is too small for XFeat") && !err.contains("panicked"), "{err}");
}

#[test]
fn the_same_image_twice_is_a_rotation_without_a_translation() {
    // identical images: the rotation (none) is determined, the translation direction is not;
    // the record says so and its confidence is low, with K and without
    let a = scan24().join("images/000000.png");
    let dir = tempfile::tempdir().unwrap();
    let list = pair_list(dir.path(), 1);
    let k: Vec<f64> = serde_json::from_value(estimates(&list)[0]["k_a"].clone()).unwrap();
    let given = format!("{},{},{},{}", k[0], k[4], k[2], k[5]);
    for args in [vec![], vec!["--intrinsics", given.as_str()], vec!["--method", "features"]] {
        let o = relpose().arg("infer").arg(&a).arg(&a).args(&args).arg("--json").output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(
            (v["source"].as_str(), v["degeneracy"].as_str()),
            (Some("matches"), Some("pure_rotation")),
            "{v}"
        );
        assert!(v["confidence"].as_f64().unwrap() <= 0.2, "{v}");
        assert!(v["rotation_angle_deg"].as_f64().unwrap() < 0.1, "{v}");
        assert!(stderr(&o).contains("translation direction is not"), "{}", stderr(&o));
    }
    // two different views with their K: determined
    let b = scan24().join("images/000001.png");
    let o = relpose()
        .arg("infer")
        .arg(&a)
        .arg(&b)
        .args(["--intrinsics", &given, "--json"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["degeneracy"], "none", "{v}");
}
