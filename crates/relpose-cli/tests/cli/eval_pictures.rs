//! End-to-end tests of `relpose eval`'s pictures (the errors histogram, the worst pairs'
//! thumbnails) and its output grammar (--format, messages on stderr), on the real DTU images
//! of the fixtures and the tiny fixture model. They need ONNX Runtime, as infer_eval.rs.

use std::path::{Path, PathBuf};

use crate::common::{eval_tiny as eval, relpose, scene, stderr, stdout};
use relpose_core::contact_sheet::{ROW_HEIGHT, WIDTH};

/// The first `n` pairs of the DTU scan 24 fixture (49 real 384x384 images), as a list in `dir`.
fn dtu_pairs(dir: &Path, n: usize) -> PathBuf {
    let par = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/data/dtu_scan24_384/scan24_par.txt");
    let all = dir.join("all.json");
    let o = relpose().arg("pairs").arg(&par).arg("--out").arg(&all).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let pairs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&all).unwrap()).unwrap();
    let list = dir.join("pairs.json");
    std::fs::write(&list, serde_json::to_string(&pairs[..n]).unwrap()).unwrap();
    list
}

fn png_size(path: &Path) -> (u32, u32) {
    let image = image::open(path).unwrap();
    (image.width(), image.height())
}

#[test]
fn eval_draws_the_error_histogram_and_the_worst_pairs_of_real_images() {
    let dir = tempfile::tempdir().unwrap();
    let list = dtu_pairs(dir.path(), 10);
    let out = dir.path().join("eval");
    let o = eval(&list, &out, &["--worst", "4", "--compare-method", "features"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // stdout holds the summary alone; what was written is said on stderr.
    let text = stdout(&o);
    assert!(text.starts_with("10 pairs (10 with ground truth)") && !text.contains("wrote"));
    assert!(stderr(&o).contains("wrote") && stderr(&o).contains("worst.png"), "{}", stderr(&o));
    let svg = std::fs::read_to_string(out.join("errors.svg")).unwrap();
    for label in ["cnn:tiny_model (10 pairs)", "features:xfeat (10 pairs)", "0-1", "90-180"] {
        assert!(svg.contains(label), "{label} not in errors.svg");
    }
    assert_eq!(png_size(&out.join("errors.png")), (800, 560));
    // Four rows of thumbnails (each at most 200 pixels high: a constant the core checks).
    assert_eq!(png_size(&out.join("worst.png")), (WIDTH, 4 * ROW_HEIGHT));
    // Six by default.
    let o = eval(&list, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(png_size(&out.join("worst.png")), (WIDTH, 6 * ROW_HEIGHT));
}

#[test]
fn worst_zero_writes_no_thumbnails_and_a_bad_worst_png_is_refused_first() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let out = dir.path().join("eval");
    // worst.png is a folder: refused before the model runs, nothing written.
    std::fs::create_dir_all(out.join("worst.png")).unwrap();
    let o = eval(&list, &out, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("worst.png"), "{}", stderr(&o));
    assert!(!out.join("estimates.json").exists() && !out.join("errors.png").exists());
    // --worst 0 draws none, so the folder is no matter.
    let o = eval(&list, &out, &["--worst", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("errors.svg").is_file() && out.join("worst.png").is_dir());
    assert!(!stderr(&o).contains("worst.png"), "{}", stderr(&o));
    // Beyond the bound: a usage error.
    let o = eval(&list, &out, &["--worst", "101"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn unreadable_images_under_keep_going_are_thumbnails_that_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    std::fs::write(dir.path().join("images/001.png"), b"broken").unwrap();
    let out = dir.path().join("eval");
    let o = eval(&list, &out, &["--keep-going"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    // The three pairs, the two failed ones (with 001.png) first, as rows.
    assert_eq!(png_size(&out.join("worst.png")), (WIDTH, 3 * ROW_HEIGHT));
    let sheet = image::open(out.join("worst.png")).unwrap().to_rgb8();
    // The failed pairs' 001.png (image b of the first, a of the second) is a grey box; the
    // third pair's images are both there.
    let grey = |y: u32| (0..WIDTH).any(|x| sheet.get_pixel(x, y).0 == [225, 225, 225]);
    assert!(grey(20) && grey(ROW_HEIGHT + 20) && !grey(2 * ROW_HEIGHT + 20));
}

#[test]
fn eval_prints_the_summary_as_json_with_format_or_its_alias() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let out = dir.path().join("eval");
    for flags in [&["--format", "json"][..], &["--json"]] {
        let o = eval(&list, &out, flags);
        assert!(o.status.success(), "{}", stderr(&o));
        let printed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let written: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(printed, written);
    }
    let o = eval(&list, &out, &["--format", "text"]);
    assert!(o.status.success() && stdout(&o).contains("AUC of max(ROE, RTE)"));
    // The alias and a format: a usage error, as is a format eval does not print.
    for flags in [&["--json", "--format", "text"][..], &["--format", "csv"]] {
        assert_eq!(eval(&list, &out, flags).status.code(), Some(2));
    }
}
