//! End-to-end: an image stored turned with an EXIF orientation gives the record of the upright
//! image (issue 30: stored rotated with orientation 6, the CNN was 9.9 degrees off against
//! 24.2 upright and two-stage fell back to the CNN).

use std::path::Path;

use crate::common::{relpose, stderr};
use image::ImageEncoder as _;

/// `rgb` turned 90 degrees counter-clockwise and stored as a PNG whose EXIF orientation 6
/// ("turn 90 degrees clockwise to display") turns it back.
fn store_turned(rgb: &image::RgbImage, path: &Path) {
    store_png(&image::imageops::rotate270(rgb), 6, path);
}

/// `stored` as a PNG whose EXIF says orientation `value`.
fn store_png(stored: &image::RgbImage, value: u8, path: &Path) {
    let mut exif = b"II\x2a\0\x08\0\0\0\x01\0\x12\x01\x03\0\x01\0\0\0".to_vec();
    exif.extend([value, 0, 0, 0, 0, 0, 0, 0]);
    let mut out = Vec::new();
    let mut encoder = image::codecs::png::PngEncoder::new(&mut out);
    encoder.set_exif_metadata(exif).unwrap();
    encoder
        .write_image(
            stored.as_raw(),
            stored.width(),
            stored.height(),
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    std::fs::write(path, out).unwrap();
}

fn record(a: &Path, b: &Path, method: &[&str]) -> serde_json::Value {
    let o = relpose().arg("infer").arg(a).arg(b).args(method).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let map = v.as_object_mut().unwrap();
    for key in ["image_a", "image_b", "id_a", "id_b", "time_ms"] {
        map.remove(key);
    }
    v
}

#[test]
fn a_pair_stored_turned_with_orientation_6_gives_the_upright_record() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example");
    let a = example.join("dtu_scan24_000.png");
    let upright = example.join("dtu_scan24_010.png");
    let dir = tempfile::tempdir().unwrap();
    let turned = dir.path().join("dtu_scan24_010_orientation6.png");
    store_turned(&image::open(&upright).unwrap().to_rgb8(), &turned);
    // the default (two-stage: XFeat matches, not rotation invariant) and the CNN alone
    for method in [&[][..], &["--method", "cnn"][..]] {
        let want = record(&a, &upright, method);
        let got = record(&a, &turned, method);
        // bit-identical: the same pixels reach the same networks and solver
        assert_eq!(got, want, "{method:?}");
        if method.is_empty() {
            assert_eq!(got["source"], "matches", "{got}");
            assert!(got["inliers"].as_u64().unwrap() > 100, "{got}");
        }
    }
}

/// A Middlebury line of `camera`: `name K R t`, row-major.
fn par_line(name: &str, camera: &relpose_core::Camera) -> String {
    let r = camera.pose.rotation_matrix();
    let mut v: Vec<f64> = Vec::new();
    for m in [camera.k, r] {
        for i in 0..3 {
            for j in 0..3 {
                v.push(m[(i, j)]);
            }
        }
    }
    v.extend(camera.pose.translation.iter());
    let numbers: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
    format!("{name} {}", numbers.join(" "))
}

/// The ground truth of a dataset whose camera is for the pixels as stored (as COLMAP's of a
/// phone's photo) is turned with the image: pair list and evaluation agree with the upright
/// originals; a mirrored image is refused by name.
#[test]
fn ground_truth_of_a_turned_image_is_turned_with_it() {
    use relpose_core::orientation::{Orientation, upright_camera};
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example");
    let dir = tempfile::tempdir().unwrap();
    let scene = relpose_core::datasets::middlebury::load(&example.join("example_par.txt")).unwrap();
    // the stored image and its camera: the upright one turned 90 degrees counter-clockwise
    let b = &scene.views[1];
    let stored_camera =
        upright_camera(&b.camera, Orientation::Rotate270, b.image_size).unwrap().unwrap();
    std::fs::copy(example.join("dtu_scan24_000.png"), dir.path().join("dtu_scan24_000.png"))
        .unwrap();
    store_turned(
        &image::open(example.join("dtu_scan24_010.png")).unwrap().to_rgb8(),
        &dir.path().join("dtu_scan24_010.png"),
    );
    let par = dir.path().join("example_par.txt");
    std::fs::write(
        &par,
        format!(
            "2\n{}\n{}\n",
            par_line("dtu_scan24_000.png", &scene.views[0].camera),
            par_line("dtu_scan24_010.png", &stored_camera)
        ),
    )
    .unwrap();
    let pairs_of = |par: &Path, out: &Path| {
        let o = relpose()
            .arg("pairs")
            .arg(par)
            .args(["--min-overlap", "0", "--out"])
            .arg(out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
        v[0].clone()
    };
    let want = pairs_of(&example.join("example_par.txt"), &dir.path().join("want.json"));
    let got = pairs_of(&par, &dir.path().join("got.json"));
    let close = |key: &str| {
        let (w, g) = (want[key].as_array().unwrap(), got[key].as_array().unwrap());
        assert_eq!(w.len(), g.len());
        for (w, g) in w.iter().zip(g) {
            let (w, g) = (w.as_f64().unwrap(), g.as_f64().unwrap());
            assert!((w - g).abs() < 1e-6 * (1.0 + w.abs()), "{key}: {want} vs {got}");
        }
    };
    for key in ["k_a", "k_b", "q", "t", "size_a", "size_b"] {
        close(key);
    }
    // evaluation: the estimate on the decoded (upright) image against the turned ground truth
    let eval = |list: &str| {
        let out = dir.path().join(format!("eval_{list}"));
        let o = relpose()
            .args(["eval", "--method", "cnn", "--pairs"])
            .arg(dir.path().join(list))
            .arg("--out-dir")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let text = std::fs::read_to_string(out.join("estimates.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        (v[0]["roe_deg"].as_f64().unwrap(), v[0]["rte_deg"].as_f64().unwrap())
    };
    let (roe, rte) = eval("got.json");
    let (roe_upright, rte_upright) = {
        let list = dir.path().join("want_here.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("want.json")).unwrap())
                .unwrap();
        for key in ["image_a", "image_b"] {
            let name = Path::new(v[0][key].as_str().unwrap()).file_name().unwrap().to_owned();
            v[0][key] = example.join(name).to_string_lossy().into_owned().into();
        }
        std::fs::write(&list, v.to_string()).unwrap();
        eval("want_here.json")
    };
    assert!(
        (roe - roe_upright).abs() < 1e-6 && (rte - rte_upright).abs() < 1e-6,
        "{roe} {rte} vs {roe_upright} {rte_upright}"
    );

    // mirrored (EXIF 2): refused, naming the image and the value
    let upright = image::open(example.join("dtu_scan24_010.png")).unwrap().to_rgb8();
    store_png(
        &image::imageops::flip_horizontal(&upright),
        2,
        &dir.path().join("dtu_scan24_010.png"),
    );
    let o = relpose()
        .arg("pairs")
        .arg(&par)
        .args(["--min-overlap", "0", "--out"])
        .arg(dir.path().join("m.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("dtu_scan24_010.png") && err.contains("orientation 2"), "{err}");
}
