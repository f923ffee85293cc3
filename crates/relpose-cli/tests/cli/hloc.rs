//! hloc pair lists end to end: `relpose pairs` writes a `pairs.txt`, `relpose infer --pairs`
//! reads it back and estimates (the tiny fixture model; needs ONNX Runtime, as `outputs.rs`).

use std::path::{Path, PathBuf};

use crate::common::{relpose, stderr, tiny_model};

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example").canonicalize().unwrap()
}

fn write_pairs(out: &Path, extra: &[&str]) -> std::process::Output {
    relpose()
        .arg("pairs")
        .arg(example().join("example_par.txt"))
        .args(["--min-overlap", "0"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn pairs_writes_an_hloc_list_that_infer_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let list = dir.path().join("lists/pairs.txt");
    let o = write_pairs(&list, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Names relative to the folder holding the images, which stderr names.
    assert_eq!(std::fs::read_to_string(&list).unwrap(), "dtu_scan24_000.png dtu_scan24_010.png\n");
    assert!(stderr(&o).contains(&format!("--images {}", example().display())), "{}", stderr(&o));

    let out = dir.path().join("estimates.json");
    let infer = |list: &Path, images: Option<&Path>| {
        let mut cmd = relpose();
        cmd.args(["infer", "--method", "cnn", "--pairs"])
            .arg(list)
            .arg("--model")
            .arg(tiny_model());
        if let Some(images) = images {
            cmd.arg("--images").arg(images);
        }
        cmd.arg("--out").arg(&out).output().unwrap()
    };
    let o = infer(&list, Some(&example()));
    assert!(o.status.success(), "{}", stderr(&o));
    let records = relpose_core::records::read_estimates(&out).unwrap();
    assert_eq!(records.len(), 1);
    let r = &records[0];
    assert!(r.q.is_some() && r.t.is_some() && !r.failed, "{r:?}");
    assert!(r.image_a.as_deref().unwrap().ends_with("dtu_scan24_000.png"), "{r:?}");
    // Without --images, names resolve against the list's folder, where the images are not.
    let o = infer(&list, None);
    assert!(!o.status.success() && stderr(&o).contains("dtu_scan24_000.png"), "{}", stderr(&o));

    // --image-root: names keep the folders below it.
    let o = write_pairs(&list, &["--image-root", example().parent().unwrap().to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(&list).unwrap(),
        "example/dtu_scan24_000.png example/dtu_scan24_010.png\n"
    );

    // A line of three names is refused with its line.
    std::fs::write(&list, "# hloc\na.png b.png c.png\n").unwrap();
    let o = infer(&list, Some(&example()));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("pairs.txt:2: 3 field(s)"), "{}", stderr(&o));
}

#[test]
fn txt_is_refused_for_estimates_and_formats_must_agree() {
    let dir = tempfile::tempdir().unwrap();
    let o = write_pairs(&dir.path().join("pairs.json"), &["--format", "hloc"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--format hloc and --out"), "{}", stderr(&o));
    // --image-root is not silently ignored for other formats.
    let o = write_pairs(&dir.path().join("pairs.json"), &["--image-root", "."]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--image-root is for an hloc list"), "{}", stderr(&o));
    assert!(!dir.path().join("pairs.json").exists());
    // --format hloc to standard output.
    let o = relpose()
        .arg("pairs")
        .arg(example().join("example_par.txt"))
        .args(["--min-overlap", "0", "--format", "hloc"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout), "dtu_scan24_000.png dtu_scan24_010.png\n");
    // An estimates file cannot be .txt: an hloc list holds no pose.
    let list = dir.path().join("pairs.txt");
    assert!(write_pairs(&list, &[]).status.success());
    let o = relpose()
        .args(["infer", "--method", "cnn", "--pairs"])
        .arg(&list)
        .arg("--images")
        .arg(example())
        .arg("--out")
        .arg(dir.path().join("estimates.txt"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains(".txt names no records format"), "{}", stderr(&o));
}
