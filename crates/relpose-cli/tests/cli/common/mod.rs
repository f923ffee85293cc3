//! What the CLI's end-to-end tests share: the binary, the tiny fixture model, a made-up scene.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn relpose() -> Command {
    Command::new(env!("CARGO_BIN_EXE_relpose"))
}

pub fn tiny_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/tiny_model")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `relpose eval --method cnn` on `list` with the tiny model, into `out_dir`, with `extra`.
pub fn eval_tiny(list: &Path, out_dir: &Path, extra: &[&str]) -> Output {
    relpose()
        .args(["eval", "--method", "cnn", "--pairs"])
        .arg(list)
        .arg("--out-dir")
        .arg(out_dir)
        .arg("--model")
        .arg(tiny_model())
        .args(extra)
        .output()
        .unwrap()
}

/// Writes `n` non-square PNGs of `width` + 10 k by `height` pixels and a pair list over all
/// pairs with made-up ground truth (rotation by 0.05 (b - a) rad about y, translation x).
pub fn scene_sized(dir: &Path, n: usize, width: u32, height: u32) -> PathBuf {
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    for k in 0..n {
        let img = image::RgbImage::from_fn(width + 10 * k as u32, height, |x, y| {
            image::Rgb([
                ((x * 3 + k as u32 * 50) % 256) as u8,
                ((y * 2) % 256) as u8,
                ((k * 30) % 256) as u8,
            ])
        });
        img.save(images.join(format!("{k:03}.png"))).unwrap();
    }
    let mut pairs = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            let angle = 0.05 * (b - a) as f64;
            pairs.push(serde_json::json!({
                "scene": "synthetic", "index_a": a, "index_b": b,
                "id_a": format!("{a:03}"), "id_b": format!("{b:03}"),
                "image_a": format!("images/{a:03}.png"), "image_b": format!("images/{b:03}.png"),
                "size_a": [width + 10 * a as u32, height], "size_b": [width + 10 * b as u32, height],
                "q": [(angle / 2.0).cos(), 0.0, (angle / 2.0).sin(), 0.0], "t": [1.0, 0.0, 0.0],
            }));
        }
    }
    let list = dir.join("pairs.json");
    std::fs::write(&list, serde_json::to_string(&pairs).unwrap()).unwrap();
    list
}

/// [`scene_sized`] with small images (120 + 10 k by 80).
pub fn scene(dir: &Path, n: usize) -> PathBuf {
    scene_sized(dir, n, 120, 80)
}

/// Asserts a failure reported as one sentence starting `error: ` and containing `needle`.
pub fn one_line_failure(o: &Output, needle: &str) {
    assert!(!o.status.success());
    let err = stderr(o);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains(needle), "expected {needle:?} in {err}");
    assert!(!err.contains("panicked"), "{err}");
}
