//! Fuzzing of every parser and of image decoding + preprocessing, on stable Rust.
//!
//! Targets: DTU `pos_XXX.txt`, Middlebury `*_par.txt`, MVSNet `*_cam.txt` and `pair.txt`,
//! Bundler `bundle.out` and `list.txt`, Strecha `*.camera`, COLMAP `cameras`/`images`/`points3D`
//! (`.txt` and `.bin`), pair lists and estimate records in
//! JSON (with and without a byte-order mark), CSV and Parquet (also one of many rows in few
//! bytes), and image decoding + preprocessing; every seed also runs under a memory cap.
//!
//! Each target mutates the real seed files in `fuzz/corpus/<target>/` (bit flips, byte edits,
//! insertions, deletions, truncation, numbers replaced by extreme values, duplicated lines),
//! writes the result where the reader expects its file and calls the public reader. A target
//! passes when every input gives `Ok` or a typed error: a panic fails it (proptest then shrinks
//! the input to a minimal list of edits); an abort (an allocation too large) kills the test
//! binary, and the last input is left in `target/fuzz-last/<target>` to reproduce it.
//!
//! `RELPOSE_FUZZ_SECONDS` sets the time per target (default 2 s, so `cargo test` stays quick);
//! `make fuzz` runs each target for 60 s.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestError, TestRng, TestRunner};
use relpose_core::datasets::{self, colmap, dtu, mvsnet, strecha};
use relpose_core::pairs::{self, PairOptions};
use relpose_core::preprocess::{self, InputPolicy};
use relpose_core::records;

/// Numbers and characters that readers get wrong.
const EXTREMES: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e309",
    "1e15",
    "1e300",
    "1e-320",
    "0",
    "-0",
    "-1",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999",
    "0.0",
    "1",
    "",
    " ",
    "\n",
    "\t",
    "\"",
    ",",
    "{",
    "}",
    "[",
    "]",
    "\0",
    "\u{fffd}",
    "#",
];

/// One edit of a seed file.
#[derive(Debug, Clone)]
enum Edit {
    FlipBit(usize, u8),
    SetByte(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Truncate(usize),
    /// Replace the n-th whitespace/comma separated token by an extreme value.
    Token(usize, usize),
    /// Repeat the n-th line k more times.
    DuplicateLine(usize, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(p, b)| Edit::FlipBit(p, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Edit::SetByte(p, b)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 0..16))
            .prop_map(|(p, b)| Edit::Insert(p, b)),
        (any::<usize>(), 0usize..64).prop_map(|(p, n)| Edit::Delete(p, n)),
        any::<usize>().prop_map(Edit::Truncate),
        (any::<usize>(), 0..EXTREMES.len()).prop_map(|(t, v)| Edit::Token(t, v)),
        (any::<usize>(), 1usize..6).prop_map(|(l, k)| Edit::DuplicateLine(l, k)),
    ]
}

fn apply(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut data = seed.to_vec();
    for e in edits {
        let len = data.len();
        match e {
            Edit::FlipBit(p, b) if len > 0 => data[p % len] ^= 1 << b,
            Edit::SetByte(p, v) if len > 0 => data[p % len] = *v,
            Edit::Insert(p, bytes) => {
                let at = p % (len + 1);
                data.splice(at..at, bytes.iter().copied());
            }
            Edit::Delete(p, n) if len > 0 => {
                let at = p % len;
                data.drain(at..(at + n).min(len));
            }
            Edit::Truncate(p) => data.truncate(p % (len + 1)),
            Edit::Token(t, v) => {
                let spans = token_spans(&data);
                if !spans.is_empty() {
                    let (a, b) = spans[t % spans.len()];
                    data.splice(a..b, EXTREMES[*v].bytes());
                }
            }
            Edit::DuplicateLine(l, k) => {
                let lines: Vec<Vec<u8>> =
                    data.split_inclusive(|&c| c == b'\n').map(<[u8]>::to_vec).collect();
                if !lines.is_empty() {
                    let i = l % lines.len();
                    let mut out = Vec::with_capacity(data.len() * 2);
                    for (j, line) in lines.iter().enumerate() {
                        let times = if j == i { *k + 1 } else { 1 };
                        for _ in 0..times {
                            out.extend_from_slice(line);
                        }
                    }
                    data = out;
                }
            }
            _ => {}
        }
    }
    data
}

/// Byte ranges of the tokens between whitespace, commas, colons and brackets.
fn token_spans(data: &[u8]) -> Vec<(usize, usize)> {
    let sep = |c: u8| c.is_ascii_whitespace() || matches!(c, b',' | b':' | b'[' | b']');
    let mut spans = Vec::new();
    let mut start = None;
    for (i, &c) in data.iter().enumerate() {
        match (sep(c), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, data.len()));
    }
    spans
}

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("seed corpus {} missing: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no seeds in {}", dir.display());
    files.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

fn budget() -> Duration {
    let secs = std::env::var("RELPOSE_FUZZ_SECONDS").ok().and_then(|s| s.parse::<f64>().ok());
    Duration::from_secs_f64(secs.unwrap_or(2.0).clamp(0.0, 86_400.0))
}

/// Runs `check` on each seed, then on mutated seeds of `target` until the time budget is spent.
fn fuzz(target: &str, check: impl Fn(&[u8])) {
    let seeds = seeds(target);
    let last = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/fuzz-last");
    std::fs::create_dir_all(&last).unwrap();
    let last = last.join(target);
    for s in &seeds {
        std::fs::write(&last, s).unwrap();
        check(s);
    }
    let strategy = (0..seeds.len(), prop::collection::vec(edit(), 1..6));
    let start = Instant::now();
    let mut round: u64 = 0;
    while start.elapsed() < budget() {
        let mut rng_seed = [0u8; 32];
        rng_seed[..8].copy_from_slice(&round.to_le_bytes());
        let name = &target.as_bytes()[..target.len().min(24)];
        rng_seed[8..8 + name.len()].copy_from_slice(name);
        let config = Config { cases: 64, failure_persistence: None, ..Config::default() };
        let mut runner =
            TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &rng_seed));
        let result = runner.run(&strategy, |(i, edits)| {
            let input = apply(&seeds[i], &edits);
            std::fs::write(&last, &input).unwrap();
            check(&input);
            Ok(())
        });
        if let Err(TestError::Fail(reason, (i, edits))) = result {
            let input = apply(&seeds[i], &edits);
            std::fs::write(&last, &input).unwrap();
            panic!(
                "fuzz target {target} failed: {reason}\nseed {i}, edits {edits:?}\n\
                 input ({} bytes) left in {}",
                input.len(),
                last.display()
            );
        }
        round += 1;
    }
    eprintln!("fuzz {target}: {} mutated inputs in {:.1?}", round * 64, start.elapsed());
}

/// A folder with small images at the paths the seeds name.
fn scene_dir(images: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for name in images {
        let path = dir.path().join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        image::RgbImage::from_pixel(8, 6, image::Rgb([90, 120, 150])).save(&path).unwrap();
    }
    dir
}

/// A scene that loads must also give pairs (or a typed error).
fn load_and_pair(path: &Path) {
    if let Ok(scene) = datasets::load(path) {
        let _ = pairs::generate(&scene, &PairOptions::default());
    }
}

#[test]
fn fuzz_dtu_projection() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("pos_001.txt");
    fuzz("dtu_pos", |bytes| {
        std::fs::write(&file, bytes).unwrap();
        let _ = dtu::read_camera(&file);
    });
}

#[test]
fn fuzz_middlebury_par() {
    let dir = scene_dir(&["a.png", "b.png", "c.png"]);
    let par = dir.path().join("x_par.txt");
    fuzz("middlebury_par", |bytes| {
        std::fs::write(&par, bytes).unwrap();
        load_and_pair(&par);
    });
}

#[test]
fn fuzz_mvsnet_cam() {
    let dir = scene_dir(&["images/00000000.png", "images/00000001.png"]);
    std::fs::create_dir_all(dir.path().join("cams")).unwrap();
    let other = seeds("mvsnet_cam").remove(0);
    std::fs::write(dir.path().join("cams/00000001_cam.txt"), other).unwrap();
    let cam = dir.path().join("cams/00000000_cam.txt");
    fuzz("mvsnet_cam", |bytes| {
        std::fs::write(&cam, bytes).unwrap();
        let _ = mvsnet::read_cam(&cam);
        load_and_pair(dir.path());
    });
}

#[test]
fn fuzz_mvsnet_pair() {
    let dir = scene_dir(&["images/00000000.png", "images/00000001.png"]);
    std::fs::create_dir_all(dir.path().join("cams")).unwrap();
    let cams = seeds("mvsnet_cam");
    std::fs::write(dir.path().join("cams/00000000_cam.txt"), &cams[0]).unwrap();
    std::fs::write(dir.path().join("cams/00000001_cam.txt"), &cams[cams.len() - 1]).unwrap();
    let pair = dir.path().join("pair.txt");
    fuzz("mvsnet_pair", |bytes| {
        std::fs::write(&pair, bytes).unwrap();
        let _ = mvsnet::read_pair_file(&pair);
        load_and_pair(dir.path());
    });
}

#[test]
fn fuzz_bundler() {
    let dir = scene_dir(&["a.png", "b.png", "c.png"]);
    std::fs::write(dir.path().join("list.txt"), "a.png\nb.png\nc.png\n").unwrap();
    let bundle = dir.path().join("gt_bundle.out");
    fuzz("bundler", |bytes| {
        std::fs::write(&bundle, bytes).unwrap();
        load_and_pair(dir.path());
    });
}

#[test]
fn fuzz_bundler_list() {
    let dir = scene_dir(&["a.png", "b.png", "c.png"]);
    std::fs::write(dir.path().join("gt_bundle.out"), &seeds("bundler")[0]).unwrap();
    let list = dir.path().join("list.txt");
    fuzz("bundler_list", |bytes| {
        std::fs::write(&list, bytes).unwrap();
        load_and_pair(dir.path());
    });
}

#[test]
fn fuzz_strecha_camera() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("gt_dense_cameras")).unwrap();
    for name in ["0000.jpg", "0001.jpg"] {
        let path = dir.path().join("images").join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        image::RgbImage::from_pixel(48, 32, image::Rgb([90, 120, 150])).save(&path).unwrap();
    }
    let seeds = seeds("strecha_camera");
    std::fs::write(dir.path().join("gt_dense_cameras/0001.jpg.camera"), &seeds[0]).unwrap();
    let camera = dir.path().join("gt_dense_cameras/0000.jpg.camera");
    fuzz("strecha_camera", |bytes| {
        std::fs::write(&camera, bytes).unwrap();
        let _ = strecha::read_camera(&camera);
        load_and_pair(dir.path());
    });
}

fn fuzz_records(target: &str, name: &str, read: fn(&Path)) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join(name);
    fuzz(target, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        read(&file);
    });
}

#[test]
fn fuzz_pair_list_json() {
    fuzz_records("pairs_json", "pairs.json", |p| drop(records::read_pairs(p)));
}

#[test]
fn fuzz_pair_list_csv() {
    fuzz_records("pairs_csv", "pairs.csv", |p| drop(records::read_pairs(p)));
}

#[test]
fn fuzz_estimates_json() {
    fuzz_records("estimates_json", "estimates.json", |p| drop(records::read_estimates(p)));
}

#[test]
fn fuzz_estimates_csv() {
    fuzz_records("estimates_csv", "estimates.csv", |p| drop(records::read_estimates(p)));
}

#[test]
fn fuzz_records_parquet() {
    // Seeds: a pair list without ground truth (`relpose pairs --retrieval`) and its estimates.
    fuzz_records("records_parquet", "records.parquet", |p| {
        drop(records::read_pairs(p));
        drop(records::read_estimates(p));
    });
}

#[test]
fn fuzz_parquet_many_rows() {
    // Seed: 200,000 rows in 26 KB (row amplification). Rows are converted as decoded, so a
    // read holds about 1 KB a row; `every_corpus_stays_under_a_memory_cap` runs this seed
    // under a 512 MiB address-space limit (the rows decoded first took about 1.3 GB).
    fuzz_records("parquet_rows", "rows.parquet", |p| {
        if let Ok(pairs) = records::read_pairs(p) {
            assert!(pairs.len() <= 10_000_000);
        }
    });
}

/// The address-space cap of `every_corpus_stays_under_a_memory_cap`, KiB: 512 MiB.
const CAP_KIB: u64 = 512 << 10;

/// Runs every target's seeds (no mutations) in a child of this test binary whose address
/// space is capped at [`CAP_KIB`] (`ulimit -v`), so that a reader whose memory is not
/// proportional to what its input holds fails here (an allocation failure aborts the child).
#[test]
#[cfg(unix)]
fn every_corpus_stays_under_a_memory_cap() {
    if std::env::var_os("RELPOSE_FUZZ_CAPPED").is_some() {
        return; // the child itself
    }
    let exe = std::env::current_exe().unwrap();
    let script = format!(
        "ulimit -v {} && exec \"$0\" --test-threads 1 --skip every_corpus_stays_under",
        CAP_KIB
    );
    let o = std::process::Command::new("sh")
        .args(["-c", &script])
        .arg(&exe)
        .env("RELPOSE_FUZZ_CAPPED", "1")
        .env("RELPOSE_FUZZ_SECONDS", "0")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "seeds under a {CAP_KIB} KiB cap: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn fuzz_image_decode_and_prepare() {
    let policies = [InputPolicy::squash(227, 227), InputPolicy::shorter_crop(64, 64, 64)];
    fuzz("image", |bytes| {
        if let Ok(img) = preprocess::decode_rgb(bytes) {
            for p in &policies {
                let _ = preprocess::prepare(&img, p);
            }
        }
    });
}

/// Mutates one file of a real COLMAP model (text or binary), the others kept, and reads the
/// model (and its co-visibility pairs).
fn fuzz_colmap(target: &str, form: &str, file: &str) {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/data/colmap_strecha/sparse")
        .join(form);
    let dir = tempfile::tempdir().unwrap();
    let ext = if form == "1" { "bin" } else { "txt" };
    for name in ["cameras", "images", "points3D"] {
        let name = format!("{name}.{ext}");
        std::fs::copy(model.join(&name), dir.path().join(&name)).unwrap();
    }
    let path = dir.path().join(file);
    fuzz(target, |bytes| {
        std::fs::write(&path, bytes).unwrap();
        if let Ok(rec) = colmap::read(dir.path()) {
            let _ = pairs::generate(&rec.scene, &PairOptions::default());
            if let Some(cov) = &rec.covisibility {
                let _ = relpose_core::pairs::covisible(&rec.scene, cov, 0.0);
            }
        }
    });
}

#[test]
fn fuzz_colmap_cameras_txt() {
    fuzz_colmap("colmap_cameras_txt", "0", "cameras.txt");
}

#[test]
fn fuzz_colmap_images_txt() {
    fuzz_colmap("colmap_images_txt", "0", "images.txt");
}

#[test]
fn fuzz_colmap_points3d_txt() {
    fuzz_colmap("colmap_points3d_txt", "0", "points3D.txt");
}

#[test]
fn fuzz_colmap_cameras_bin() {
    fuzz_colmap("colmap_cameras_bin", "1", "cameras.bin");
}

#[test]
fn fuzz_colmap_images_bin() {
    fuzz_colmap("colmap_images_bin", "1", "images.bin");
}

#[test]
fn fuzz_colmap_points3d_bin() {
    fuzz_colmap("colmap_points3d_bin", "1", "points3D.bin");
}

#[test]
fn fuzz_intrinsics_csv() {
    fuzz_records("intrinsics_csv", "k.csv", |p| {
        drop(relpose_core::pipeline::intrinsics::IntrinsicsTable::read(p));
    });
}

#[test]
fn fuzz_intrinsics_json() {
    fuzz_records("intrinsics_json", "k.json", |p| {
        drop(relpose_core::pipeline::intrinsics::IntrinsicsTable::read(p));
    });
}

/// The EXIF reader on mutated JPEGs with focal lengths: K or none, never a panic, and any K
/// it gives is a valid one.
#[test]
fn fuzz_exif_focal_length() {
    use relpose_core::pipeline::intrinsics::exif_intrinsics;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("image.jpg");
    fuzz("exif", |bytes| {
        std::fs::write(&file, bytes).unwrap();
        if let Some(k) = exif_intrinsics(&file, relpose_core::ImageSize::new(64, 48)) {
            relpose_core::camera::check_intrinsics(&k).unwrap();
        }
    });
}
