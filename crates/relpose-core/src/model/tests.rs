//! Tests of the model loader and the Siamese cache on the tiny random fixture model.
//! They need ONNX Runtime (found as in production: `.venv` above the crate, ORT_DYLIB_PATH, ...).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use image::Rgb;

use super::*;
use crate::camera::ImageSize;
use crate::source::Progress;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

fn tiny() -> Model {
    Model::load(
        &fixtures().join("tiny_model"),
        &ModelOptions::default().with_threads(1).with_batch_size(3),
    )
    .unwrap()
}

/// Non-square images with different content.
fn images(dir: &Path, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let (w, h) = (90 + 13 * k as u32, 50 + 7 * k as u32);
            let img = RgbImage::from_fn(w, h, |x, y| {
                Rgb([
                    ((x * (k as u32 + 3)) % 256) as u8,
                    ((y * 5 + k as u32 * 40) % 256) as u8,
                    ((x + y) % 256) as u8,
                ])
            });
            let path = dir.join(format!("img{k}.png"));
            img.save(&path).unwrap();
            path
        })
        .collect()
}

#[test]
fn model_is_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Model>();
}

#[test]
fn loads_tiny_model_and_reads_metadata() {
    let m = tiny();
    assert_eq!(m.policy().size, Some(ImageSize::new(64, 48)));
    assert_eq!(m.info().arch, "tiny-random");
    assert_eq!(m.embedding_shape, vec![16]);
    assert!(loaded_library().is_some());
}

#[test]
fn embedded_default_loads() {
    let m = Model::embedded_default(&ModelOptions::default().with_threads(1)).unwrap();
    assert_eq!(m.info().source, "embedded default");
    assert!(m.policy().size.is_some());
}

#[test]
fn estimate_gives_unit_outputs() {
    let m = tiny();
    let dir = tempfile::tempdir().unwrap();
    let paths = images(dir.path(), 2);
    let a = preprocess::load_rgb(&paths[0]).unwrap();
    let b = preprocess::load_rgb(&paths[1]).unwrap();
    let pose = m.estimate(&a, &b).unwrap();
    let q = pose.q_wxyz();
    assert!(q[0] >= 0.0);
    assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-9);
    assert!((pose.t().iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-9);
    // Swapping the images changes the estimate: the head sees the order.
    let swapped = m.estimate(&b, &a).unwrap();
    assert_ne!(pose.q_wxyz(), swapped.q_wxyz());
}

#[test]
fn cached_equals_naive_and_encodes_each_image_once() {
    let m = tiny();
    let dir = tempfile::tempdir().unwrap();
    let paths = images(dir.path(), 7);
    let pairs: Vec<(usize, usize)> = (0..7).flat_map(|a| (a + 1..7).map(move |b| (a, b))).collect();
    let progress_calls = std::sync::atomic::AtomicUsize::new(0);
    let run = m
        .estimate_pairs(&paths, &pairs, &CacheOptions::default(), &|p| {
            assert!(p.done <= p.total);
            progress_calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
    assert_eq!(run.stats.images_encoded, 7);
    assert_eq!(run.stats.encoder_runs, 3); // batches of 3: 3 + 3 + 1
    assert!(progress_calls.into_inner() >= 4);
    let naive = m.estimate_pairs_naive(&paths, &pairs).unwrap();
    assert_eq!(naive.len(), pairs.len());
    for (k, (cached, plain)) in run.estimates.iter().zip(&naive).enumerate() {
        let cached = cached.pose().unwrap();
        for (x, y) in cached.q_wxyz().iter().zip(plain.q_wxyz()) {
            assert!((x - y).abs() < 1e-5, "pair {k}: q {x} vs {y}");
        }
        for (x, y) in cached.t().iter().zip(plain.t()) {
            assert!((x - y).abs() < 1e-5, "pair {k}: t {x} vs {y}");
        }
    }
}

#[test]
fn batched_encoding_matches_single() {
    let m = tiny();
    let dir = tempfile::tempdir().unwrap();
    let paths = images(dir.path(), 3);
    let prepared: Vec<ChwImage> =
        paths.iter().map(|p| m.prepare(&preprocess::load_rgb(p).unwrap()).unwrap()).collect();
    let batch = m.encode(&prepared.iter().collect::<Vec<_>>()).unwrap();
    for (p, e) in prepared.iter().zip(&batch) {
        let single = m.encode(&[p]).unwrap();
        for (x, y) in single[0].values().iter().zip(e.values()) {
            assert!((x - y).abs() < 1e-5);
        }
    }
}

#[test]
fn keep_going_skips_unreadable_images() {
    let m = tiny();
    let dir = tempfile::tempdir().unwrap();
    let mut paths = images(dir.path(), 3);
    let junk = dir.path().join("junk.jpg");
    std::fs::write(&junk, b"not a jpeg").unwrap();
    paths.push(junk);
    let pairs = vec![(0, 1), (1, 3), (2, 0), (3, 2)];
    let run =
        m.estimate_pairs(&paths, &pairs, &CacheOptions { keep_going: true }, &|_| {}).unwrap();
    assert_eq!(run.image_failures.len(), 1);
    assert_eq!(run.image_failures[0].index, 3);
    let ok: Vec<bool> = run.estimates.iter().map(|e| e.pose().is_some()).collect();
    assert_eq!(ok, [true, false, true, false]);
    assert!(matches!(run.estimates[1], PairOutcome::Failed(PairFailure::Image { index: 3 })));
    let err = m.estimate_pairs(&paths, &pairs, &CacheOptions::default(), &|_| {}).unwrap_err();
    assert!(matches!(err, ModelError::Image { .. }), "{err}");
    assert!(err.to_string().contains("junk.jpg"), "{err}");
}

#[test]
fn pair_index_out_of_range() {
    let m = tiny();
    let paths: Vec<PathBuf> = vec![PathBuf::from("a.png")];
    let err = m
        .estimate_pairs(&paths, &[(0, 1)], &CacheOptions { keep_going: true }, &|_| {})
        .unwrap_err();
    assert!(matches!(err, ModelError::PairIndex { index: 1, count: 1, .. }));
}

#[test]
fn wrong_sized_input_is_rejected() {
    let m = tiny();
    let chw = preprocess::prepare(&RgbImage::new(10, 10), &InputPolicy::squash(32, 32)).unwrap();
    assert!(matches!(m.encode(&[&chw]), Err(ModelError::InputSize { .. })));
    let short = Embedding::flat(vec![0.0; 5]);
    assert!(matches!(
        m.head(&[(&short, &short)]),
        Err(ModelError::EmbeddingSize { expected: 16, got: 5 })
    ));
}

#[test]
fn loading_errors_are_typed_and_clear() {
    let opts = ModelOptions::default().with_threads(1);
    let dir = tempfile::tempdir().unwrap();
    let err = Model::load(&dir.path().join("nope"), &opts).unwrap_err();
    assert!(matches!(err, ModelError::ModelNotFound { .. }), "{err}");

    let err = Model::load(&fixtures().join("tiny_model/encoder.onnx"), &opts).unwrap_err();
    assert!(matches!(err, ModelError::NotAFolder { .. }), "{err}");

    let half = dir.path().join("half");
    std::fs::create_dir(&half).unwrap();
    std::fs::copy(fixtures().join("tiny_model/encoder.onnx"), half.join("encoder.onnx")).unwrap();
    let err = Model::load(&half, &opts).unwrap_err();
    assert!(matches!(err, ModelError::MissingFile { file: "head.onnx", .. }), "{err}");

    let junk = dir.path().join("junk");
    std::fs::create_dir(&junk).unwrap();
    std::fs::write(junk.join("encoder.onnx"), b"this is not protobuf").unwrap();
    std::fs::copy(fixtures().join("tiny_model/head.onnx"), junk.join("head.onnx")).unwrap();
    let err = Model::load(&junk, &opts).unwrap_err();
    assert!(matches!(err, ModelError::Onnx(crate::onnx::OnnxError::InvalidOnnx { .. })), "{err}");
    assert!(err.to_string().contains("is not a valid ONNX model"), "{err}");

    let bad = fixtures().join("bad_models");
    let err = Model::load(&bad.join("wrong_input_size"), &opts).unwrap_err();
    assert!(matches!(err, ModelError::Signature { .. }), "{err}");
    assert!(err.to_string().contains("80x60"), "{err}");
    let err = Model::load(&bad.join("no_format"), &opts).unwrap_err();
    assert!(matches!(err, ModelError::FormatVersion { got: None, .. }), "{err}");
    let err = Model::load(&bad.join("wrong_input_name"), &opts).unwrap_err();
    assert!(matches!(err, ModelError::Signature { .. }), "{err}");
    assert!(err.to_string().contains("`image`"), "{err}");
    let err = Model::load(&bad.join("head_mismatch"), &opts).unwrap_err();
    assert!(matches!(err, ModelError::Signature { .. }), "{err}");
}

#[test]
fn a_run_stops_when_its_progress_says_so() {
    let m = tiny();
    let dir = tempfile::tempdir().unwrap();
    let paths = images(dir.path(), 7);
    let pairs: Vec<(usize, usize)> = (0..6).map(|k| (k, k + 1)).collect();
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let err = m
        .estimate_pairs_until(&paths, &pairs, &CacheOptions::default(), &|p| {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if p.done >= 3 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        })
        .unwrap_err();
    // Batches of 3 images: the first report (3 of 7 + 6 steps) stops the run.
    assert!(matches!(err, ModelError::Interrupted { done: 3, total: 13 }), "{err}");
    assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), 1);
    let run = m
        .estimate_pairs_until(&paths, &pairs, &CacheOptions::default(), &|_| {
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(run.estimates.len(), 6);
}

#[test]
fn embedded_estimates_equal_the_cached_run_and_stop_when_asked() {
    let m = tiny(); // batches of 3 images, so 24 pairs per head run
    let dir = tempfile::tempdir().unwrap();
    let paths = images(dir.path(), 7);
    let go = |_: Progress| ControlFlow::Continue(());
    let embeddings = m.embed_images(&paths, &go).unwrap();
    assert_eq!(embeddings.len(), 7);
    assert_eq!(m.head_batch_size(), 3 * HEAD_BATCH_FACTOR);
    let pairs: Vec<(usize, usize)> = (0..7).flat_map(|a| (a + 1..7).map(move |b| (a, b))).collect();
    let by_embedding: Vec<(&Embedding, &Embedding)> =
        pairs.iter().map(|&(a, b)| (&embeddings[a], &embeddings[b])).collect();
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let poses = m
        .estimate_embedded(&by_embedding, &|p| {
            assert!(p.done <= p.total && p.total == pairs.len());
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(calls.into_inner(), 1); // 21 pairs fit in one head run
    let run = m.estimate_pairs(&paths, &pairs, &CacheOptions::default(), &|_| {}).unwrap();
    for (k, (pose, cached)) in poses.iter().zip(&run.estimates).enumerate() {
        let cached = cached.pose().unwrap();
        for (x, y) in pose.q_wxyz().iter().zip(cached.q_wxyz()) {
            assert!((x - y).abs() < 1e-6, "pair {k}: q {x} vs {y}");
        }
    }
    // Stopping after the first encoder run: 3 of the 7 images were encoded.
    let err = m.embed_images(&paths, &|_| ControlFlow::Break(())).unwrap_err();
    assert!(matches!(err, ModelError::Interrupted { done: 3, total: 7 }), "{err}");
    let err = m.estimate_embedded(&by_embedding, &|_| ControlFlow::Break(())).unwrap_err();
    assert!(matches!(err, ModelError::Interrupted { done: 21, total: 21 }), "{err}");
    // An unreadable image names itself.
    std::fs::write(&paths[4], b"not an image").unwrap();
    let err = m.embed_images(&paths, &go).unwrap_err();
    assert!(matches!(err, ModelError::Image { .. }) && err.to_string().contains("img4"), "{err}");
}

#[test]
fn maps_of_any_size_keep_their_shapes_and_pairs_of_mixed_sizes_run_as_one_by_one() {
    // tests/fixtures/tiny_map_model: `dynamic`, embeddings [6, h, w] maps; its head reads the
    // mean of each map and of its first row, so a wrong height/width would change the pose.
    let m = Model::load(
        &fixtures().join("tiny_map_model"),
        &ModelOptions::default().with_threads(1).with_batch_size(2),
    )
    .unwrap();
    assert!(m.takes_maps_of_any_size() && !tiny().takes_maps_of_any_size());
    let dir = tempfile::tempdir().unwrap();
    let paths = images(dir.path(), 4); // 90x50, 103x57, 116x64, 129x71
    let go = |_: Progress| ControlFlow::Continue(());
    let embeddings = m.embed_images(&paths, &go).unwrap();
    let shapes: Vec<&[usize]> = embeddings.iter().map(Embedding::shape).collect();
    assert_eq!(shapes, [&[6, 7, 12][..], &[6, 8, 13], &[6, 8, 15], &[6, 9, 17]]);
    let pairs: Vec<(usize, usize)> = vec![(0, 1), (0, 1), (1, 0), (2, 3), (0, 3), (3, 3), (2, 1)];
    let run = m.estimate_pairs(&paths, &pairs, &CacheOptions::default(), &|_| {}).unwrap();
    for (k, &(a, b)) in pairs.iter().enumerate() {
        let one = m.estimate(&load(&paths[a]), &load(&paths[b])).unwrap();
        let cached = run.estimates[k].pose().unwrap();
        for (x, y) in one.q_wxyz().iter().zip(cached.q_wxyz()) {
            assert!((x - y).abs() < 1e-6, "pair {k}: q {x} vs {y}");
        }
    }
    // A flattened map has lost its size: refused by name, not run on a guessed shape.
    let flat = Embedding::flat(embeddings[0].values().to_vec());
    let err = m.head(&[(&flat, &embeddings[1])]).unwrap_err();
    assert!(matches!(err, ModelError::EmbeddingShape { .. }), "{err}");
    assert!(err.to_string().contains("[6, ?, ?]"), "{err}");
    // so is a map with another number of channels than the model's
    let thin = Embedding::with_shape(vec![0.0; 4 * 7 * 12], vec![4, 7, 12]).unwrap();
    let err = m.head(&[(&thin, &embeddings[1])]).unwrap_err();
    assert!(matches!(err, ModelError::EmbeddingShape { .. }), "{err}");
    assert!(Embedding::with_shape(vec![0.0; 5], vec![2, 2]).is_none());
}

fn load(path: &Path) -> RgbImage {
    image::open(path).unwrap().to_rgb8()
}

#[test]
fn map_head_runs_split_by_shape_and_by_the_similarity_budget() {
    let map =
        |h: usize, w: usize| Embedding::with_shape(vec![0.0; 2 * h * w], vec![2, h, w]).unwrap();
    let (small, other, big) = (map(3, 4), map(4, 3), map(64, 64));
    let pairs = [
        (&small, &small),
        (&small, &small),
        (&small, &other), // b changes shape
        (&small, &other),
        (&other, &other), // a changes shape
        (&big, &big),     // 4096 x 4096 positions: 2 pairs per 2^25
        (&big, &big),
        (&big, &big),
    ];
    let runs = map_head_runs(&pairs, HEAD_SIMILARITY_BUDGET);
    assert_eq!(runs, [0..2, 2..4, 4..5, 5..7, 7..8]);
    // a budget smaller than one pair still runs every pair, one at a time
    assert_eq!(map_head_runs(&pairs[..2], 1), [0..1, 1..2]);
    assert!(map_head_runs(&[], 1).is_empty());
}
