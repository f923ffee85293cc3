//! End-to-end tests of `relpose infer` and `relpose eval` on the tiny random fixture model.
//! They need ONNX Runtime (found as in production: `.venv` above the repository,
//! ORT_DYLIB_PATH, the onnxruntime package of `python3`, system paths).

use crate::common::{one_line_failure, relpose, scene, stderr, stdout, tiny_model};

#[test]
fn infer_two_images_text_and_json() {
    let dir = tempfile::tempdir().unwrap();
    scene(dir.path(), 2);
    let a = dir.path().join("images/000.png");
    let b = dir.path().join("images/001.png");
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("q (w, x, y, z):")
            && text.contains("t (unit):")
            && text.contains("rotation angle:"),
        "{text}"
    );
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .arg("--json")
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let q: Vec<f64> = serde_json::from_value(v["q"].clone()).unwrap();
    let t: Vec<f64> = serde_json::from_value(v["t"].clone()).unwrap();
    assert!((q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9 && q[0] >= 0.0);
    assert!((t.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    assert_eq!(v["method"], "cnn:tiny_model");
    // The embedded default works from any folder with no flags.
    let o = relpose()
        .current_dir(dir.path())
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn infer_pair_list_writes_records() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 5);
    for name in ["est.csv", "est.json"] {
        let out = dir.path().join(name);
        let o = relpose()
            .args(["infer", "--method", "cnn", "--pairs"])
            .arg(&list)
            .arg("--out")
            .arg(&out)
            .arg("--model")
            .arg(tiny_model())
            .args(["--batch", "2"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stderr(&o).contains("10 pairs over 5 images"), "{}", stderr(&o));
        let records = relpose_core::records::read_estimates(&out).unwrap();
        assert_eq!(records.len(), 10);
        assert!(
            records
                .iter()
                .all(|r| !r.failed && r.roe_deg.is_some() && r.method == "cnn:tiny_model")
        );
    }
    // --images overrides the list's folder.
    let moved = tempfile::tempdir().unwrap();
    std::fs::copy(&list, moved.path().join("pairs.json")).unwrap();
    let o = relpose()
        .args(["infer", "--method", "cnn", "--pairs"])
        .arg(moved.path().join("pairs.json"))
        .arg("--images")
        .arg(dir.path())
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 10);
}

#[test]
fn eval_writes_summary_and_curves_with_compare() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 4);
    // Another method's records: perfect on every pair but one failure.
    let pairs = relpose_core::records::read_pairs(&list).unwrap();
    let other: Vec<_> = pairs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let pose = (i != 0)
                .then(|| relpose_core::RelativePose::from_raw(p.q.unwrap(), p.t.unwrap()).unwrap());
            relpose_core::records::EstimateRecord::new("oracle", p, pose.as_ref(), 1.0)
        })
        .collect();
    let cmp = dir.path().join("oracle.csv");
    relpose_core::records::write_estimates(&cmp, &other).unwrap();
    let out = dir.path().join("eval");
    let o = relpose()
        .args(["eval", "--method", "cnn", "--pairs"])
        .arg(&list)
        .arg("--out-dir")
        .arg(&out)
        .arg("--compare")
        .arg(&cmp)
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("ROE")
            && text.contains("RTE")
            && text.contains("oracle")
            && text.contains("cnn:tiny_model"),
        "{text}"
    );
    for f in ["estimates.json", "summary.json", "roe.svg", "roe.png", "rte.svg", "rte.png"] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let oracle = &summary[1];
    assert_eq!(oracle["method"], "oracle");
    // 5 of 6 pairs exact, one failure at 180 degrees.
    assert_eq!(oracle["roe"]["count"], 6);
    assert!(oracle["roe"]["median_deg"].as_f64().unwrap() < 1e-6);
    assert!((oracle["roe"]["mean_deg"].as_f64().unwrap() - 30.0).abs() < 1e-6);
    assert!(std::fs::read_to_string(out.join("roe.svg")).unwrap().contains("oracle"));
}

#[test]
fn failures_are_one_sentence_and_nonzero() {
    let dir = tempfile::tempdir().unwrap();
    let list = scene(dir.path(), 3);
    let a = dir.path().join("images/000.png");
    let b = dir.path().join("images/001.png");
    // Missing model folder.
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .arg("--model")
        .arg(dir.path().join("none"))
        .output()
        .unwrap();
    one_line_failure(&o, "does not exist");
    // Non-ONNX file.
    let junk = dir.path().join("junk_model");
    std::fs::create_dir(&junk).unwrap();
    std::fs::write(junk.join("encoder.onnx"), b"GIF89a not onnx").unwrap();
    std::fs::write(junk.join("head.onnx"), b"GIF89a not onnx").unwrap();
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .arg("--model")
        .arg(&junk)
        .output()
        .unwrap();
    one_line_failure(&o, "is not a valid ONNX model");
    // Wrong input shapes.
    let bad = tiny_model().join("../bad_models/wrong_input_size");
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .arg("--model")
        .arg(&bad)
        .output()
        .unwrap();
    one_line_failure(&o, "input `image` should be float32 [N, 3, 60, 80]");
    // Missing runtime.
    let o = relpose()
        .args(["infer", "--method", "cnn"])
        .arg(&a)
        .arg(&b)
        .env("ORT_DYLIB_PATH", dir.path().join("nolib.so"))
        .output()
        .unwrap();
    one_line_failure(&o, "pip install onnxruntime==1.31.1");
    // Empty pair list.
    let empty = dir.path().join("empty.json");
    std::fs::write(&empty, "[]").unwrap();
    let o = relpose().args(["infer", "--method", "cnn", "--pairs"]).arg(&empty).output().unwrap();
    one_line_failure(&o, "the list is empty");
    let o = relpose().args(["eval", "--method", "cnn", "--pairs"]).arg(&empty).output().unwrap();
    one_line_failure(&o, "the list is empty");
    // An unreadable image stops the run, or is skipped with --keep-going.
    std::fs::write(dir.path().join("images/001.png"), b"broken").unwrap();
    let o = relpose()
        .args(["infer", "--method", "cnn", "--pairs"])
        .arg(&list)
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    one_line_failure(&o, "001.png");
    let o = relpose()
        .args(["eval", "--method", "cnn", "--keep-going", "--pairs"])
        .arg(&list)
        .arg("--out-dir")
        .arg(dir.path().join("ev"))
        .arg("--model")
        .arg(tiny_model())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipped 1 unreadable image"), "{}", stderr(&o));
    assert!(stderr(&o).contains("2 of the 3 pairs failed"), "{}", stderr(&o));
    let recs =
        relpose_core::records::read_estimates(&dir.path().join("ev/estimates.json")).unwrap();
    assert_eq!(recs.iter().filter(|r| r.failed).count(), 2);
    assert!(recs.iter().filter(|r| r.failed).all(|r| r.roe_or_failure() == Some(180.0)));
}
