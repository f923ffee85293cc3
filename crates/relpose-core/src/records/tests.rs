//! Tests of pair lists and estimate records: errors, checks, and round trips through every
//! format.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::metrics;
use crate::pose::RelativePose;

fn pair() -> PairRecord {
    PairRecord {
        id_a: Some("001".into()),
        id_b: Some("002".into()),
        image_a: Some("a.png".into()),
        image_b: Some("b.png".into()),
        q: Some([1.0, 0.0, 0.0, 0.0]),
        t: Some([1.0, 0.0, 0.0]),
        ..PairRecord::default()
    }
}

#[test]
fn record_errors_and_failures() {
    let est = RelativePose::new(
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.0)),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .unwrap();
    let r = EstimateRecord::new("cnn:test", &pair(), Some(&est), 2.5);
    assert!((r.roe_deg.unwrap() - 0.1f64.to_degrees()).abs() < 1e-9);
    assert!((r.rte_deg.unwrap() - 90.0).abs() < 1e-9);
    let f = EstimateRecord::new("cnn:test", &pair(), None, 1.0);
    assert!(f.failed && f.q.is_none());
    assert_eq!(f.roe_or_failure(), Some(180.0));
    let no_gt = EstimateRecord::new("cnn:test", &PairRecord::default(), Some(&est), 1.0);
    assert_eq!(no_gt.roe_deg, None);
    // A pair of one view with itself is refused; a reversed pair is a pair (b to a).
    let same = PairRecord { index_a: Some(3), index_b: Some(3), ..pair() };
    let same = PairRecord { image_b: same.image_a.clone(), ..same };
    assert!(same.check().unwrap_err().contains("both 3: a pair of one view with itself"));
    assert!(PairRecord { index_a: Some(5), index_b: Some(2), ..pair() }.check().is_ok());
}

#[test]
fn estimates_round_trip_json_and_csv() {
    let dir = tempfile::tempdir().unwrap();
    let est = RelativePose::new(
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.1, 0.0)),
        &Vector3::new(0.2, 1.0, 0.1),
    )
    .unwrap();
    let records = vec![
        EstimateRecord::new("m", &pair(), Some(&est), 2.5),
        EstimateRecord::new("m", &pair(), None, 1.0),
    ];
    for name in ["e.json", "e.csv"] {
        let p = dir.path().join(name);
        write_estimates(&p, &records).unwrap();
        let back = read_estimates(&p).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1], records[1]);
        for (x, y) in back[0].q.unwrap().iter().zip(records[0].q.unwrap()) {
            assert!((x - y).abs() < 1e-12);
        }
    }
}

#[test]
fn reads_pair_lists_json_and_csv() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("p.json");
    std::fs::write(&json, r#"[{"scene":"scan1","id_a":"001","id_b":"002","image_a":"a.png","image_b":null,"size_a":[1600,1200],"q":[1,0,0,0],"t":[0,0,1],"overlap":0.5}]"#).unwrap();
    let p = read_pairs(&json).unwrap();
    assert_eq!(p[0].size_a, Some([1600, 1200]));
    assert_eq!(p[0].image_b, None);
    let csv = dir.path().join("p.csv");
    std::fs::write(
        &csv,
        "image_a,image_b,q_w,q_x,q_y,q_z,t_x,t_y,t_z\na.png,b.png,1,0,0,0,0,0,1\nc.png,d.png,,,,,,,\n",
    )
    .unwrap();
    let p = read_pairs(&csv).unwrap();
    assert_eq!(p[0].q, Some([1.0, 0.0, 0.0, 0.0]));
    assert_eq!(p[1].q, None);
    std::fs::write(&csv, "image_a,image_b,q_w,q_x,q_y,q_z\na.png,b.png,x,0,0,0\n").unwrap();
    let err = read_pairs(&csv).unwrap_err();
    assert!(err.to_string().contains("p.csv:2: column q_w"), "{err}");
    let empty = dir.path().join("empty.json");
    std::fs::write(&empty, "[]").unwrap();
    assert!(matches!(read_pairs(&empty), Err(RecordsError::Empty { .. })));
    // a UTF-8 byte-order mark before JSON or a CSV header is not content
    let bom = dir.path().join("bom.json");
    std::fs::write(&bom, "\u{feff}[{\"image_a\":\"a.png\",\"image_b\":\"b.png\"}]").unwrap();
    assert_eq!(read_pairs(&bom).unwrap()[0].image_a.as_deref(), Some("a.png"));
    let bom = dir.path().join("bom.csv");
    std::fs::write(&bom, "\u{feff}image_a,image_b\na.png,b.png\n").unwrap();
    assert_eq!(read_pairs(&bom).unwrap()[0].image_b.as_deref(), Some("b.png"));
}

const HEADER: &str = "image_a,image_b,q_w,q_x,q_y,q_z,t_x,t_y,t_z";

fn csv_error(dir: &Path, text: &str) -> String {
    let p = dir.join("p.csv");
    std::fs::write(&p, text).unwrap();
    read_pairs(&p).unwrap_err().to_string()
}

#[test]
fn non_finite_and_partial_csv_cells_are_rejected_with_the_line() {
    let d = tempfile::tempdir().unwrap();
    let good = "a.png,b.png,1,0,0,0,0,0,1";
    for bad in ["nan", "NaN", "inf", "-inf", "1e999"] {
        let text = format!("{HEADER}\n{good}\nc.png,d.png,1,0,{bad},0,0,0,1\n");
        let msg = csv_error(d.path(), &text);
        assert!(msg.contains("p.csv:3: column q_y") && msg.contains("finite"), "{bad}: {msg}");
    }
    // A header without q_z: the ground truth is not silently dropped.
    let msg = csv_error(d.path(), "image_a,image_b,q_w,q_x,q_y,t_x,t_y,t_z\na,b,1,0,0,0,0,1\n");
    assert!(msg.contains("no column q_z"), "{msg}");
    // A short row loses nothing silently either.
    let msg = csv_error(d.path(), &format!("{HEADER}\n{good}\na.png,b.png,1,0,0,0\n"));
    assert!(msg.contains("p.csv: line 3") && msg.contains("6 cells") && msg.contains("9"), "{msg}");
    // Part of a vector set.
    let msg = csv_error(d.path(), &format!("{HEADER}\na.png,b.png,1,0,0,,0,0,1\n"));
    assert!(msg.contains("line 2") && msg.contains("q_z is empty"), "{msg}");
    // Invalid ground truth: zero quaternion, zero direction.
    let msg = csv_error(d.path(), &format!("{HEADER}\na.png,b.png,0,0,0,0,0,0,1\n"));
    assert!(msg.contains("line 2") && msg.contains("q is not a valid quaternion"), "{msg}");
    let msg = csv_error(d.path(), &format!("{HEADER}\na.png,b.png,1,0,0,0,0,0,0\n"));
    assert!(msg.contains("line 2") && msg.contains("t is not a valid"), "{msg}");
    let msg = csv_error(d.path(), "image_a,image_b,size_a_w\na.png,b.png,10\n");
    assert!(msg.contains("line 2") && msg.contains("size_a"), "{msg}");
    // Huge but valid values are read (the metrics normalise them safely).
    let p = d.path().join("p.csv");
    std::fs::write(&p, format!("{HEADER}\na.png,b.png,1e308,1e308,0,0,0,0,1\n")).unwrap();
    assert_eq!(read_pairs(&p).unwrap()[0].q, Some([1e308, 1e308, 0.0, 0.0]));
}

#[test]
fn invalid_json_ground_truth_is_rejected_with_the_entry() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("p.json");
    let entry = |q: &str, t: &str| {
        format!(
            r#"{{"id_a":"001","id_b":"002","image_a":"a.png","image_b":"b.png","q":{q},"t":{t}}}"#
        )
    };
    let write =
        |entries: &[String]| std::fs::write(&p, format!("[{}]", entries.join(","))).unwrap();
    write(&[entry("[1,0,0,0]", "[0,0,1]"), entry("[0,0,0,0]", "[0,0,1]")]);
    let msg = read_pairs(&p).unwrap_err().to_string();
    assert!(
        msg.contains("entry 2 (001-002)") && msg.contains("q is not a valid quaternion"),
        "{msg}"
    );
    write(&[entry("[1,0,0,0]", "[0,0,0]")]);
    assert!(read_pairs(&p).unwrap_err().to_string().contains("t is not a valid"));
    // JSON cannot spell NaN or infinity; a number beyond f64 is an error too.
    for bad in ["NaN", "1e999", "Infinity"] {
        write(&[entry(&format!("[1,0,{bad},0]"), "[0,0,1]")]);
        assert!(read_pairs(&p).is_err(), "{bad}");
    }
    std::fs::write(&p, r#"[{"overlap": 1.5}]"#).unwrap();
    assert!(read_pairs(&p).unwrap_err().to_string().contains("overlap 1.5"));
}

#[test]
fn invalid_ground_truth_is_never_scored() {
    let est = RelativePose::new(
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.0)),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .unwrap();
    // Zero quaternion: neither 180 nor any other score, and writing refuses it.
    let zero = PairRecord { q: Some([0.0; 4]), ..pair() };
    let r = EstimateRecord::new("m", &zero, Some(&est), 1.0);
    assert_eq!((r.roe_deg, r.failed), (None, false));
    let d = tempfile::tempdir().unwrap();
    let err = write_estimates(&d.path().join("e.json"), &[r]).unwrap_err().to_string();
    assert!(err.contains("entry 1 (001-002)") && err.contains("q_gt"), "{err}");
    assert!(!d.path().join("e.json").exists());
    // Huge quaternion: scored with its true angle (the estimate's 5.7 degrees), not 0.
    let huge = PairRecord { q: Some([1e308, 0.0, 0.0, 0.0]), ..pair() };
    let r = EstimateRecord::new("m", &huge, Some(&est), 1.0);
    assert!((r.roe_deg.unwrap() - 0.1f64.to_degrees()).abs() < 1e-9, "{:?}", r.roe_deg);
    let huge90 = PairRecord { q: Some([1e308, 1e308, 0.0, 0.0]), ..pair() };
    let r = EstimateRecord::new("m", &huge90, Some(&est), 1.0);
    let expected = metrics::rotation_error_deg(est.q_wxyz(), [1.0, 1.0, 0.0, 0.0]).unwrap();
    assert!((r.roe_deg.unwrap() - expected).abs() < 1e-9 && expected > 80.0);
}

#[test]
fn estimates_with_non_finite_values_are_neither_written_nor_read() {
    let d = tempfile::tempdir().unwrap();
    let est = RelativePose::new(UnitQuaternion::identity(), &Vector3::new(0.0, 0.0, 1.0)).unwrap();
    let good = EstimateRecord::new("m", &pair(), Some(&est), 1.0);
    for (name, bad) in [
        ("time", EstimateRecord { time_ms: f64::NAN, ..good.clone() }),
        ("roe", EstimateRecord { roe_deg: Some(f64::INFINITY), ..good.clone() }),
        ("q", EstimateRecord { q: Some([f64::NAN, 0.0, 0.0, 1.0]), ..good.clone() }),
        ("no errors", EstimateRecord { roe_deg: None, ..good.clone() }),
        ("no q", EstimateRecord { q: None, ..good.clone() }),
        ("confidence", EstimateRecord { confidence: Some(1.5), ..good.clone() }),
    ] {
        for file in ["e.json", "e.csv", "e.parquet"] {
            let p = d.path().join(file);
            assert!(write_estimates(&p, &[good.clone(), bad.clone()]).is_err(), "{name} {file}");
            assert!(!p.exists(), "{name} {file}");
        }
    }
    // Hand-made files with such values are refused on reading, with the line (CSV); files
    // without the last three (optional) columns, as written before they existed, read.
    let p = d.path().join("e.csv");
    let row = "m,001,002,a.png,b.png,1,0,0,0,0,0,1,1,0,0,0,1,0,0,0,nan,false,,1";
    std::fs::write(&p, format!("{}\n{row}\n", ESTIMATE_COLUMNS[..24].join(","))).unwrap();
    let msg = read_estimates(&p).unwrap_err().to_string();
    assert!(msg.contains("e.csv:2: column rte_deg"), "{msg}");
    std::fs::write(
        &p,
        format!("{}\n{}\n", ESTIMATE_COLUMNS[..24].join(","), row.replace("nan", "90")),
    )
    .unwrap();
    assert_eq!(read_estimates(&p).unwrap()[0].rte_deg, Some(90.0));
    let p = d.path().join("e.json");
    let mut v = serde_json::to_value([&good]).unwrap();
    v[0]["roe_deg"] = serde_json::json!(200.0);
    std::fs::write(&p, v.to_string()).unwrap();
    let msg = read_estimates(&p).unwrap_err().to_string();
    assert!(msg.contains("entry 1") && msg.contains("roe_deg 200"), "{msg}");
}

#[test]
fn oversized_files_are_refused_without_reading_them_whole() {
    let d = tempfile::tempdir().unwrap();
    // JSON, and an hloc list (its own reader, the same bound).
    for name in ["big.json", "big.txt"] {
        let p = d.path().join(name);
        let f = std::fs::File::create(&p).unwrap();
        f.set_len(crate::io::DEFAULT_MAX_FILE_BYTES + 1).unwrap();
        // A regular file over the limit fails on its size, before any byte is read.
        let msg = read_pairs(&p).unwrap_err().to_string();
        assert!(msg.contains("bytes") && !msg.contains("NUL"), "{name}: {msg}");
    }
}

#[test]
fn pair_lists_are_written_into_new_folders_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let scene = crate::datasets::dtu::bundled_rig(49).unwrap();
    let pairs =
        crate::pairs::generate(&scene, &crate::pairs::PairOptions::default()).unwrap().pairs;
    let mut read = Vec::new();
    for (name, format) in
        [("p.json", Format::Json), ("p.csv", Format::Csv), ("p.parquet", Format::Parquet)]
    {
        let out = dir.path().join("new/folder").join(name);
        write_pairs(Some(&out), &pairs, format).unwrap();
        let back = read_pairs(&out).unwrap();
        assert_eq!(back.len(), pairs.len());
        assert_eq!(back[3].q, Some(pairs[3].q));
        assert_eq!(back[3].id_b.as_deref(), Some(pairs[3].id_b.as_str()));
        read.push(back);
    }
    // The three formats hold the same list.
    assert!(read.windows(2).all(|w| w[0] == w[1]));
}
