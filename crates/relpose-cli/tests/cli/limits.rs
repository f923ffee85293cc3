//! End-to-end tests of the CLI on odd and hostile input sizes: every image size prepares,
//! truncated or endless files and sizes beyond the limits are one clear error (never an
//! abort, a grey image or an unbounded allocation), and `synth` refuses what it cannot do.
//! The `infer` tests need ONNX Runtime (found as in production: `.venv` above the
//! repository, ORT_DYLIB_PATH, the onnxruntime package of `python3`, system paths).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn relpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_relpose")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A failure with one clear sentence: exit code 1 (not a signal), `error: ...` containing
/// every `needle`, and no panic message.
fn assert_clear_error(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "expected exit code 1, got {:?}: {err}", o.status);
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

/// A usage error from the argument parser (exit code 2) naming the flag's range.
fn assert_usage_error(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "expected a usage error, got {:?}: {err}", o.status);
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

/// A textured image of `w` x `h` pixels written as PNG.
fn png(dir: &Path, name: &str, w: u32, h: u32) -> PathBuf {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x % 251) as u8, (y % 241) as u8, ((x / 7 + y / 5) % 256) as u8])
    });
    let p = dir.join(name);
    img.save(&p).unwrap();
    p
}

/// A deterministic stream of image sizes in [100, 4000) (SplitMix64).
fn random_sizes(seed: u64, n: usize) -> Vec<(u32, u32)> {
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        100 + ((z ^ (z >> 31)) % 3900) as u32
    };
    (0..n).map(|_| (next(), next())).collect()
}

#[test]
fn infer_prepares_images_of_every_size() {
    // 1296x968 and 968x1296 were refused ("Size of the crop box is out of the image
    // boundaries") with the default 227x227 model, as were about 7 % of random sizes.
    let dir = tempfile::tempdir().unwrap();
    let mut sizes = vec![(1296, 968), (968, 1296)];
    sizes.extend(random_sizes(14, 14));
    let mut pairs = Vec::new();
    for (k, (w, h)) in sizes.iter().enumerate() {
        png(dir.path(), &format!("{k:02}.png"), *w, *h);
        if k % 2 == 1 {
            pairs.push(serde_json::json!({
                "scene": "sizes", "index_a": k - 1, "index_b": k,
                "id_a": format!("{:02}", k - 1), "id_b": format!("{k:02}"),
                "image_a": format!("{:02}.png", k - 1), "image_b": format!("{k:02}.png"),
            }));
        }
    }
    let list = dir.path().join("pairs.json");
    std::fs::write(&list, serde_json::to_string(&pairs).unwrap()).unwrap();
    let out = dir.path().join("estimates.json");
    let o = relpose(&["infer", "--method", "cnn", "--pairs", s(&list), "--out", s(&out)]);
    assert!(o.status.success(), "{sizes:?}: {}", stderr(&o));
    let records: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(records.len(), sizes.len() / 2);
    for r in &records {
        assert_ne!(r["failed"], true, "{r}");
    }
    // The two sizes of the report, as a pair of their own.
    let a = dir.path().join("00.png");
    let b = dir.path().join("01.png");
    let o = relpose(&["infer", "--method", "cnn", s(&a), s(&b)]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn truncated_images_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/example/dtu_scan24_000.png");
    let rgb = image::open(&real).unwrap().to_rgb8();
    let jpeg_path = dir.path().join("whole.jpg");
    rgb.save(&jpeg_path).unwrap();
    let other = png(dir.path(), "other.png", 300, 200);
    for (whole, ext) in [(real.clone(), "png"), (jpeg_path, "jpg")] {
        let bytes = std::fs::read(&whole).unwrap();
        for cut in [700, bytes.len() / 2, bytes.len() - 2] {
            let p = dir.path().join(format!("cut_{cut}.{ext}"));
            std::fs::write(&p, &bytes[..cut]).unwrap();
            let o = relpose(&["infer", "--method", "cnn", s(&p), s(&other)]);
            assert_clear_error(&o, &["truncated", &format!("cut_{cut}.{ext}")]);
        }
        let o = relpose(&["infer", "--method", "cnn", s(&whole), s(&other)]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
}

/// A PNG of `width` x 1 black pixels (a few kilobytes: it compresses well).
fn wide_png(path: &Path, width: u32) {
    use image::ImageEncoder;
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    image::codecs::png::PngEncoder::new_with_quality(
        file,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::NoFilter,
    )
    .write_image(&vec![0u8; width as usize], width, 1, image::ExtendedColorType::L8)
    .unwrap();
}

#[test]
fn huge_and_endless_images_are_clear_errors() {
    // A 9.8 KB 10,000,000x1 PNG made the resizer take 7 GB; 50,000,000x1 aborted (34 GB).
    let dir = tempfile::tempdir().unwrap();
    let other = png(dir.path(), "other.png", 300, 200);
    for width in [10_000_000, 50_000_000] {
        let p = dir.path().join(format!("wide_{width}.png"));
        wide_png(&p, width);
        assert!(std::fs::metadata(&p).unwrap().len() < 100_000);
        let o = relpose(&["infer", "--method", "cnn", s(&p), s(&other)]);
        assert_clear_error(&o, &["too large", "65535 pixels a side", &format!("{width}x1")]);
    }
    #[cfg(unix)]
    {
        let o = relpose(&["infer", "--method", "cnn", "/dev/zero", s(&other)]);
        assert_clear_error(&o, &["/dev/zero", "not a PNG or JPEG"]);
    }
}

#[test]
fn threads_are_bounded() {
    for command in [["infer", "a.png", "b.png"], ["eval", "--pairs", "pairs.json"]] {
        let o = relpose(&[&command[..], &["--threads", "10000"]].concat());
        assert_usage_error(&o, &["--threads", "1 to 256"]);
        let o = relpose(&[&command[..], &["--threads", "0"]].concat());
        assert_usage_error(&o, &["--threads"]);
    }
}

#[test]
fn synth_refuses_sizes_beyond_the_limits() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scan");
    let o = relpose(&["synth", "--out", s(&out), "--size", "20000x20000"]);
    assert_clear_error(&o, &["20000x20000", "too large", "RELPOSE_MAX_IMAGE_PIXELS"]);
    let o = relpose(&["synth", "--out", s(&out), "--size", "100000x10"]);
    assert_clear_error(&o, &["100000x10", "65535 pixels a side"]);
    let sheet = dir.path().join("sheet.png");
    let o = relpose(&["synth", "--contact-sheet", s(&sheet), "--sheet-pairs", "1000000"]);
    assert_usage_error(&o, &["--sheet-pairs", "1 to 32"]);
    let o = relpose(&["synth", "--contact-sheet", s(&sheet), "--sheet-pairs", "0"]);
    assert_usage_error(&o, &["--sheet-pairs"]);
    let o = relpose(&["synth", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(help.contains("RELPOSE_MAX_IMAGE_PIXELS") && help.contains("1-32"), "{help}");
}

#[test]
fn synth_into_a_folder_with_files_needs_force() {
    let dir = tempfile::tempdir().unwrap();
    let keep = dir.path().join("notes.txt");
    std::fs::write(&keep, "mine").unwrap();
    let args = ["synth", "--out", s(dir.path()), "--size", "40x30", "--rig", "dtu49"];
    let o = relpose(&args);
    assert_clear_error(&o, &["not empty", "--force"]);
    assert!(!dir.path().join("Calibration").exists(), "nothing is written when refused");
    let mut forced = args.to_vec();
    forced.push("--force");
    let o = relpose(&forced);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("Rectified/scan1/rect_049_3_r5000.png").is_file());
    assert_eq!(std::fs::read_to_string(&keep).unwrap(), "mine");
    // A new or empty folder needs no --force.
    let fresh = dir.path().join("fresh");
    let o = relpose(&["synth", "--out", s(&fresh), "--size", "40x30"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[cfg(unix)]
#[test]
fn pair_lists_from_endless_input_are_errors() {
    let o = relpose(&["infer", "--method", "cnn", "--pairs", "/dev/zero"]);
    assert_clear_error(&o, &["/dev/zero", "not a text file"]);
}

#[test]
fn batch_and_thread_counts_out_of_range_are_usage_errors_naming_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let a = png(dir.path(), "a.png", 64, 48);
    for bad in ["18446744073709551615", "0", "-1", "1025", "99999999999999999999999999"] {
        let o = relpose(&["infer", s(&a), s(&a), "--method", "cnn", "--batch", bad]);
        assert_usage_error(&o, &["--batch", "from 1 to 1024", bad]);
        assert!(!stderr(&o).contains("panicked"));
    }
    for bad in ["-1", "0", "257"] {
        let o = relpose(&["infer", s(&a), s(&a), "--method", "cnn", "--threads", bad]);
        assert_usage_error(&o, &["--threads", "from 1 to 256", bad]);
    }
}

#[test]
fn negative_values_are_refused_by_their_range_not_taken_for_flags() {
    for (args, says) in [
        (&["pairs", "--rig", "--min-overlap", "-1"][..], "minimum overlap -1 is not in [0, 1]"),
        (&["infer", "--batch", "-1", "a.png", "b.png"][..], "from 1 to 1024, got '-1'"),
        (&["eval", "--pairs", "p.json", "--max-deg", "-5"][..], "-5"),
    ] {
        let o = relpose(args);
        let err = stderr(&o);
        assert!(!err.contains("unexpected argument"), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert_ne!(o.status.code(), Some(0), "{args:?}");
    }
}

#[test]
fn an_out_extension_that_names_no_format_or_another_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let yaml = out("pairs.yaml");
    let o = relpose(&["pairs", "--rig", "--out", &yaml]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(".yaml names no records format"), "{}", stderr(&o));
    // .txt is an hloc pair list, which names images: the rig has none.
    let txt = out("pairs.txt");
    let o = relpose(&["pairs", "--rig", "--out", &txt]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("pair 1 has no image_a"), "{}", stderr(&o));
    let json = out("pairs.json");
    let o = relpose(&["pairs", "--rig", "--format", "csv", "--out", &json]);
    assert!(stderr(&o).contains("--format csv and --out"), "{}", stderr(&o));
    assert!(![&yaml, &txt, &json].iter().any(|p| Path::new(p).exists()));
    let o = relpose(&["pairs", "--rig", "--format", "csv", "--out", &out("pairs.csv")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = relpose(&["infer", "a.png", "b.png", "--out", &txt]);
    assert!(stderr(&o).contains(".txt names no records format"), "{}", stderr(&o));
}
