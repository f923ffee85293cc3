"""The Estimator binding on the tiny random fixture model: shapes, caching, errors."""

import json
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import relpose
from relpose import _relpose, errors

FIXTURES = Path(__file__).parent / "fixtures"
TINY = FIXTURES / "tiny_model"
#: What a record says when the pair has no intrinsics and its pose came from matches.
UNKNOWN_FOCAL = ("shared_focal", "prior_focal", "cnn_focal")


def images(tmp_path: Path, n: int) -> list[Path]:
    rng = np.random.default_rng(0)
    paths = []
    for k in range(n):
        arr = rng.integers(0, 255, size=(60 + 5 * k, 90, 3), dtype=np.uint8)
        p = tmp_path / f"{k}.png"
        Image.fromarray(arr).save(p)
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def est() -> _relpose.Estimator:
    return _relpose.Estimator(TINY, threads=1, batch_size=2, method="cnn")


def test_info_and_default_model() -> None:
    e = _relpose.Estimator(TINY, threads=1)
    assert e.info["input_size"] == (64, 48)
    assert e.info["metadata"]["relpose.format"] == "1"
    default = _relpose.Estimator(None, threads=1)
    assert default.info["source"] == "embedded default"
    # the CLI's default method
    assert default.method == "two-stage" and e.method == "two-stage"


def test_estimate_paths_and_arrays_agree(est: _relpose.Estimator, tmp_path: Path) -> None:
    a, b = images(tmp_path, 2)
    from_paths = est.estimate(a, str(b))
    from_arrays = est.estimate(_relpose.load_image(a), _relpose.load_image(b))
    np.testing.assert_allclose(from_paths.q, from_arrays.q, atol=1e-6)
    np.testing.assert_allclose(from_paths.t, from_arrays.t, atol=1e-6)
    assert abs(np.linalg.norm(from_paths.q) - 1) < 1e-9 and from_paths.q[0] >= 0
    assert abs(np.linalg.norm(from_paths.t) - 1) < 1e-9
    r = from_paths.R
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert 0 <= from_paths.rotation_deg <= 180
    assert isinstance(from_paths, relpose.RelativePose)


def test_batch_and_embeddings_match_single(est: _relpose.Estimator, tmp_path: Path) -> None:
    paths = images(tmp_path, 4)
    pairs = [(paths[i], paths[j]) for i in range(4) for j in range(i + 1, 4)]
    batch = est.estimate_batch(pairs)
    emb = est.embed_batch(paths)
    assert emb.shape == (4, 16) and emb.dtype == np.float32
    np.testing.assert_allclose(est.embed(paths[2]), emb[2], atol=1e-5)
    ia = [i for i in range(4) for j in range(i + 1, 4)]
    ib = [j for i in range(4) for j in range(i + 1, 4)]
    from_emb = est.estimate_embedded(emb[ia], emb[ib])
    for (a, b), got, via in zip(pairs, batch, from_emb, strict=True):
        single = est.estimate(a, b)
        assert got is not None
        np.testing.assert_allclose(got.q, single.q, atol=1e-5)
        np.testing.assert_allclose(via.t, single.t, atol=1e-5)
    one = est.estimate_embedded(emb[0], emb[1])
    np.testing.assert_allclose(one.q, batch[0].q, atol=1e-5)


def test_prepare_uses_model_policy(est: _relpose.Estimator, tmp_path: Path) -> None:
    (a,) = images(tmp_path, 1)
    x = est.prepare(a)
    assert x.shape == (3, 48, 64)
    np.testing.assert_array_equal(x, _relpose.prepare_image(_relpose.load_image(a), 64, 48))


def test_errors(est: _relpose.Estimator, tmp_path: Path) -> None:
    (a,) = images(tmp_path, 1)
    with pytest.raises(errors.RelposeFileNotFoundError):
        _relpose.Estimator(tmp_path / "no_model")
    with pytest.raises(errors.ModelError, match="input `image`"):
        _relpose.Estimator(FIXTURES / "bad_models" / "wrong_input_size")
    with pytest.raises(FileNotFoundError):
        est.estimate(a, tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"junk")
    with pytest.raises(errors.ImageError, match=r"junk\.png"):
        est.estimate(a, tmp_path / "junk.png")
    assert est.estimate_batch([(a, tmp_path / "junk.png"), (a, a)], keep_going=True)[0] is None
    with pytest.raises(TypeError):
        est.estimate(a, 42)


def _sixteen_bit_png(path: Path) -> Path:
    """A 16-bit gray PNG using the whole range (most values above 255)."""
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:60, 0:90]
    values = (xx * 700 + yy * 90 + rng.integers(0, 2000, size=xx.shape)).clip(0, 65535)
    Image.fromarray(values.astype(np.uint16)).save(path)
    return path


def test_a_pil_image_of_any_mode_reads_as_its_file(est: _relpose.Estimator, tmp_path: Path) -> None:
    deep = _sixteen_bit_png(tmp_path / "deep.png")
    with Image.open(deep) as im:
        assert im.mode in ("I;16", "I")
        np.testing.assert_array_equal(est.prepare(im), est.prepare(deep))
        (other,) = images(tmp_path, 1)
        from_path, from_pil = est.estimate(deep, other), est.estimate(im, other)
        np.testing.assert_array_equal(from_pil.q, from_path.q)
        np.testing.assert_array_equal(from_pil.t, from_path.t)
        # Older Pillow opens 16-bit PNGs as mode I (32-bit integers): same pixels.
        np.testing.assert_array_equal(est.prepare(im.convert("I")), est.prepare(deep))
    (rgb_path,) = images(tmp_path, 1)
    with Image.open(rgb_path) as rgb:
        for mode in ("1", "L", "LA", "P", "RGB", "RGBA"):
            converted = rgb.convert(mode)
            path = tmp_path / f"mode_{mode}.png"
            converted.save(path)
            np.testing.assert_array_equal(est.prepare(converted), est.prepare(path), err_msg=mode)


def test_a_wide_pil_image_outside_sixteen_bits_is_an_error(est: _relpose.Estimator) -> None:
    with pytest.raises(errors.ImageError, match=r"\[0, 65535\]"):
        est.prepare(Image.fromarray(np.full((8, 8), 70000, dtype=np.int32)))
    for mode in ("RGB", "I;16", "I"):
        with pytest.raises(errors.ImageError, match="zero side"):
            est.prepare(Image.new(mode, (0, 3)))


def test_batch_cache_keys_paths_by_their_bytes(est: _relpose.Estimator, tmp_path: Path) -> None:
    a, b, c = images(tmp_path, 3)
    # Two names that differ only in bytes that are not UTF-8 (both display as "x\ufffd.png").
    x1 = os.fsdecode(os.path.join(os.fsencode(tmp_path), b"x\xff.png"))
    x2 = os.fsdecode(os.path.join(os.fsencode(tmp_path), b"x\xfe.png"))
    try:
        shutil.copy(a, x1)
        shutil.copy(b, x2)
    except (OSError, UnicodeError) as e:
        pytest.skip(f"this file system does not take non-UTF-8 names: {e}")
    got = est.estimate_batch([(x1, c), (x2, c), (Path(x1), c)])
    for pose, single in zip(got, [est.estimate(a, c), est.estimate(b, c), est.estimate(a, c)]):
        assert pose is not None
        np.testing.assert_allclose(pose.q, single.q, atol=1e-6)
    assert not np.allclose(got[0].q, got[1].q)


def test_batch_indexing_is_linear_in_the_number_of_paths(est: _relpose.Estimator) -> None:
    # 64,000 distinct paths: indexing them took 4.4 s when each was compared with all before;
    # the run then stops at the first missing image, so the time is the indexing.
    pairs = [(f"/nonexistent/{2 * k}.png", f"/nonexistent/{2 * k + 1}.png") for k in range(32000)]
    start = time.perf_counter()
    with pytest.raises(errors.RelposeFileNotFoundError):
        est.estimate_batch(pairs)
    assert time.perf_counter() - start < 2.0


def test_ctrl_c_interrupts_a_long_batch_within_a_second() -> None:
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach only the main thread")
    # the embedded model: tens of ms per image
    e = _relpose.Estimator(None, batch_size=4, method="cnn")
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, size=(9, 48, 64, 3), dtype=np.uint8)
    first = [(base[0], base[1]), (base[2], base[3]), (base[4], base[5])]
    e.estimate_batch(first)  # warm-up: the first run's session start-up is not per-image time
    start = time.perf_counter()
    e.estimate_batch(first)
    per_image = (time.perf_counter() - start) / 6
    # Enough distinct images (views of `base` are distinct objects) for >= 10 s of work, and
    # never fewer than 4000, so that the batch outlasts the signal on any machine.
    n = int(min(max(10.0 / per_image, 4000), 20000))
    views = [base[k % 9] for k in range(n)]
    pairs = [(views[k], views[k + 1]) for k in range(0, n - 1, 2)]
    main = threading.main_thread().ident
    assert main is not None
    timer = threading.Timer(0.5, signal.pthread_kill, (main, signal.SIGINT))
    # Python's own Ctrl-C handler, as in a terminal: a process started in the background by a
    # non-interactive shell (`make test &`) inherits SIGINT ignored, and Python then installs
    # none, so the signal would be dropped before the batch could see it.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    start = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            e.estimate_batch(pairs)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    after_signal = time.perf_counter() - start - 0.5
    assert after_signal < 1.5, (
        f"{after_signal:.2f} s after Ctrl-C ({n} images, {per_image:.3f} s each)"
    )


def test_a_runtime_other_than_the_loaded_one_is_an_error(tmp_path: Path) -> None:
    first = _relpose.Estimator(TINY, threads=1)
    loaded = first.info["runtime"]
    assert loaded is not None and Path(loaded).is_file()
    # The loaded library, named again, is fine.
    assert _relpose.Estimator(TINY, threads=1, runtime=loaded).info["runtime"] == loaded
    with pytest.raises(errors.ModelError, match="no ONNX Runtime library at"):
        _relpose.Estimator(TINY, runtime=tmp_path / "nonexistent" / "libonnxruntime.so")
    other = tmp_path / "libonnxruntime.so.1.31.1"
    other.write_bytes(b"")
    with pytest.raises(errors.ModelError, match="already loaded"):
        _relpose.Estimator(TINY, runtime=other)


def test_threads_are_bounded_like_the_cli() -> None:
    for bad in (0, -1, 257, 10**12):
        with pytest.raises(ValueError, match=f"1 to 256, got {bad}$"):
            _relpose.Estimator(TINY, threads=bad)
    # 256 passes the check, which comes before the model is read (a session of 256 threads
    # on a 2-core machine takes half a minute to build, so none is built here)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        _relpose.Estimator(TINY / "missing", threads=256)


# --- Estimator(method=...): the features and two-stage methods on the real example pair ---

EXAMPLE = Path(__file__).resolve().parent.parent / "data" / "example"
EXAMPLE_A, EXAMPLE_B = EXAMPLE / "dtu_scan24_000.png", EXAMPLE / "dtu_scan24_010.png"


def _example_k() -> list[np.ndarray]:
    """K of the two example views (example_par.txt, Middlebury layout)."""
    lines = (EXAMPLE / "example_par.txt").read_text().split("\n")[1:3]
    return [np.array([float(v) for v in line.split()[1:10]]).reshape(3, 3) for line in lines]


def _example_pair() -> dict:
    (pair,) = relpose.datasets.load(EXAMPLE / "example_par.txt").pairs(min_overlap=0)
    return pair


@pytest.fixture(scope="module")
def two_stage() -> _relpose.Estimator:
    return _relpose.Estimator(method="two-stage", threads=2)


@pytest.fixture(scope="module")
def features() -> _relpose.Estimator:
    return _relpose.Estimator(method="features", threads=2)


def test_two_stage_with_given_k_is_the_pair_list_run(two_stage: _relpose.Estimator) -> None:
    k_a, k_b = _example_k()
    e = two_stage.estimate(EXAMPLE_A, EXAMPLE_B, K_a=k_a, K_b=k_b)
    assert isinstance(e, relpose.PoseEstimate) and isinstance(e, relpose.RelativePose)
    assert two_stage.method == "two-stage" and e.method == "two-stage:default"
    assert e.intrinsics == "given" and e.source in ("matches", "cnn")
    assert e.confidence is not None and 0 <= e.confidence <= 1
    assert e.record["source"] == e.source and e.record["inliers"] == e.inliers
    # (fx, fy, cx, cy) is the same K (the skew of example_par.txt is 1e-4 pixels)
    params = [(k[0, 0], k[1, 1], k[0, 2], k[1, 2]) for k in (k_a, k_b)]
    by_params = two_stage.estimate(EXAMPLE_A, EXAMPLE_B, K_a=params[0], K_b=params[1])
    np.testing.assert_allclose(by_params.q, e.q, atol=1e-3)
    # the same pair through a pair list: the same core, the pair list's K
    pair = _example_pair()
    (rec,) = two_stage.estimate_pairs([pair])
    assert rec["method"] == e.method and rec["source"] == e.source
    assert rec["intrinsics"] == "pair_list" and not rec["failed"]
    np.testing.assert_allclose(rec["q"], e.q, atol=1e-4)
    # matches with the true K: close to the ground truth (21.8 degrees of rotation)
    if e.source == "matches":
        assert relpose.metrics.rotation_error_deg(e.q, pair["q"]) < 5.0, e


def _rgb(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def test_an_estimate_carries_its_matches_inliers_and_k(
    two_stage: _relpose.Estimator, tmp_path: Path
) -> None:
    k_a, k_b = _example_k()
    e = two_stage.estimate(EXAMPLE_A, EXAMPLE_B, K_a=k_a, K_b=k_b)
    assert e.source == "matches", e
    m, mask, scores = e.matches, e.inlier_mask, e.match_scores
    assert m.shape == (e.record["matches"], 4) and m.dtype == np.float64
    assert mask.shape == scores.shape == (len(m),) and mask.dtype == np.bool_
    assert int(mask.sum()) == e.inliers and ((scores >= 0) & (scores <= 1)).all()
    with Image.open(EXAMPLE_A) as im:
        w, h = im.size
    assert (m[:, [0, 2]] <= w).all() and (m[:, [1, 3]] <= h).all() and (m >= 0).all()
    np.testing.assert_allclose(e.K_a, k_a, atol=1e-9)
    np.testing.assert_allclose(e.K_b, k_b, atol=1e-9)
    assert e.record["k_a"] == pytest.approx(list(k_a.ravel()))
    # the pose explains its inliers: their Sampson distance under F = K_b^-T [t]x R K_a^-1
    t = e.t
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    f = np.linalg.inv(e.K_b).T @ tx @ e.R @ np.linalg.inv(e.K_a)
    xa = np.c_[m[:, :2], np.ones(len(m))]
    xb = np.c_[m[:, 2:], np.ones(len(m))]
    fa, fb = xa @ f.T, xb @ f
    num = np.einsum("ij,ij->i", xb, fa) ** 2
    sampson = np.sqrt(num / (fa[:, 0] ** 2 + fa[:, 1] ** 2 + fb[:, 0] ** 2 + fb[:, 1] ** 2))
    assert np.median(sampson[mask]) < 1.0 and np.median(sampson[~mask]) > np.median(sampson[mask])
    # the picture of it, from its files or from the arrays it was made of
    e.draw(tmp_path / "m.png", height=200)
    with Image.open(tmp_path / "m.png") as im:
        assert im.size == (200 + 8 + 200, 200 + 52)
    a, b = (_rgb(p) for p in (EXAMPLE_A, EXAMPLE_B))
    from_arrays = two_stage.estimate(a, b, K_a=k_a, K_b=k_b)
    np.testing.assert_allclose(from_arrays.matches, m)
    with pytest.raises(ValueError, match="give the images"):
        from_arrays.draw(tmp_path / "n.png")
    from_arrays.draw(tmp_path / "n.png", a, b)
    with pytest.raises(errors.RelposeError, match="does not hold the estimate's matches"):
        from_arrays.draw(tmp_path / "n.png", a[:50, :50], b)
    with pytest.raises(errors.RelposeError, match=r"\.png"):
        e.draw(tmp_path / "m.jpg")
    # the CNN's pose has no matches; neither do the records of batches
    cnn = _relpose.Estimator(threads=2, method="cnn").estimate(EXAMPLE_A, EXAMPLE_B)
    assert (cnn.matches, cnn.inlier_mask, cnn.K_a) == (None, None, None)
    cnn.draw(tmp_path / "cnn.png")


def test_the_cnn_method_keeps_its_record_fields(two_stage: _relpose.Estimator) -> None:
    cnn = _relpose.Estimator(threads=2, method="cnn")
    e = cnn.estimate(EXAMPLE_A, EXAMPLE_B)
    assert cnn.method == "cnn" and e.method == "cnn:default"
    assert (e.source, e.intrinsics) == (None, None)
    assert e.confidence is not None and 0.0 < e.confidence < 0.5
    with pytest.raises(ValueError, match="K_a / K_b"):
        cnn.estimate(EXAMPLE_A, EXAMPLE_B, K_a=np.eye(3))
    (rec,) = cnn.estimate_pairs([_example_pair()])
    np.testing.assert_allclose(rec["q"], e.q, atol=1e-5)


def test_two_stage_batches_are_its_single_estimates(
    two_stage: _relpose.Estimator, tmp_path: Path
) -> None:
    # estimate_batch runs the estimator's method (each image decoded, encoded and detected
    # once): the poses of estimate(), from paths and arrays alike, None for an unreadable image
    # under keep_going
    forward, backward = (
        two_stage.estimate(EXAMPLE_A, EXAMPLE_B),
        two_stage.estimate(EXAMPLE_B, EXAMPLE_A),
    )
    arrays = [_relpose.load_image(p) for p in (EXAMPLE_A, EXAMPLE_B)]
    missing = tmp_path / "missing.png"
    batch = two_stage.estimate_batch(
        [
            (EXAMPLE_A, EXAMPLE_B),
            (EXAMPLE_B, EXAMPLE_A),
            (arrays[0], arrays[1]),
            (EXAMPLE_A, missing),
        ],
        keep_going=True,
    )
    assert len(batch) == 4 and batch[3] is None
    for got, want in zip(batch[:3], (forward, backward, forward), strict=True):
        # one result type: the PoseEstimate of estimate(), record, matches and all
        assert isinstance(got, relpose.PoseEstimate)
        np.testing.assert_allclose(got.q, want.q, atol=1e-4)
        np.testing.assert_allclose(got.t, want.t, atol=1e-4)
        for field in ("source", "intrinsics", "degeneracy", "inliers", "method"):
            assert getattr(got, field) == getattr(want, field), field
        assert got.confidence == pytest.approx(want.confidence, abs=1e-6)
        if want.source == "matches":
            np.testing.assert_array_equal(got.matches, want.matches)
            np.testing.assert_array_equal(got.inlier_mask, want.inlier_mask)
            np.testing.assert_array_equal(got.K_a, want.K_a)
    assert batch[0].record["image_a"] == str(EXAMPLE_A)
    with pytest.raises(errors.RelposeFileNotFoundError):
        two_stage.estimate_batch([(EXAMPLE_A, missing)])
    # the estimator's intrinsics reach the batch: with the true K of both views (the example's
    # K is nearly shared), near the ground truth
    k_a, _ = _example_k()
    with_k = _relpose.Estimator(
        method="two-stage", threads=2, intrinsics=(k_a[0, 0], k_a[1, 1], k_a[0, 2], k_a[1, 2])
    )
    (pose,) = with_k.estimate_batch([(EXAMPLE_A, EXAMPLE_B)])
    assert pose is not None
    assert relpose.metrics.rotation_error_deg(pose.q, _example_pair()["q"]) < 5.0


def test_bad_methods_and_k_are_errors(features: _relpose.Estimator) -> None:
    with pytest.raises(ValueError, match="cnn, features or two-stage"):
        _relpose.Estimator(method="sift")
    with pytest.raises(ValueError, match="shape"):
        features.estimate(EXAMPLE_A, EXAMPLE_B, K_a=np.eye(2), K_b=np.eye(3))
    with pytest.raises(TypeError, match="K_b"):
        features.estimate(EXAMPLE_A, EXAMPLE_B, K_a=np.eye(3), K_b="500,500,1,1")
    with pytest.raises(errors.GeometryError, match="focal lengths must be positive"):
        features.estimate(EXAMPLE_A, EXAMPLE_B, K_a=(-5, 500, 1, 1), K_b=(5, 500, 1, 1))


def _jpeg_with_focal35(src: Path, dst: Path, f35: int) -> Path:
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = f35  # FocalLengthIn35mmFilm
    with Image.open(src) as im:
        im.convert("RGB").save(dst, quality=95, exif=exif)
    return dst


def _neighbours(data: Path) -> dict:
    """A neighbouring pair of DTU scan 24 at 384x384 (tests/fixtures/data): XFeat matches it."""
    return relpose.datasets.load(data / "dtu_scan24_384" / "scan24_par.txt").pairs(min_overlap=0.7)[
        0
    ]


def test_exif_focal_lengths_and_intrinsics_files(
    features: _relpose.Estimator, data: Path, tmp_path: Path
) -> None:
    pair = _neighbours(data)
    k_a = np.reshape(pair["k_a"], (3, 3))
    # the two views as JPEGs whose EXIF gives fx to 0.5 % (35 mm equivalent, whole mm)
    f35 = round(k_a[0, 0] * 43.2666 / np.hypot(384, 384))
    a = _jpeg_with_focal35(Path(pair["image_a"]), tmp_path / "a.jpg", f35)
    b = _jpeg_with_focal35(Path(pair["image_b"]), tmp_path / "b.jpg", f35)
    e = features.estimate(a, b)
    assert (e.intrinsics, e.source) == ("exif", "matches"), e
    assert relpose.metrics.rotation_error_deg(e.q, pair["q"]) < 5.0, e
    # the same images in memory have no EXIF: the focal length from the matches, or the
    # assumed one where they do not fix it (these views look at a common point)
    arrays = [relpose.load_image(p) for p in (a, b)]
    assert features.estimate(*arrays).intrinsics in UNKNOWN_FOCAL
    # K given for one image, the EXIF for the other: the record says exif
    assert features.estimate(a, b, K_a=k_a).intrinsics == "exif"
    # an intrinsics file (by file name) comes before the EXIF
    fx, fy, cx, cy = k_a[0, 0], k_a[1, 1], k_a[0, 2], k_a[1, 2]
    table = tmp_path / "k.csv"
    table.write_text(
        "image,fx,fy,cx,cy,width,height\n"
        f"a.jpg,{2 * fx},{2 * fy},{2 * cx + 0.5},{2 * cy + 0.5},768,768\n"
        f"b.jpg,{fx},{fy},{cx},{cy},,\n"
    )
    by_file = _relpose.Estimator(method="features", threads=2, intrinsics_file=table)
    got = by_file.estimate(a, b)
    assert got.intrinsics == "file", got
    # a.jpg's K, stated for 768x768, was rescaled to the stored 384x384: the same pose
    same = features.estimate(a, b, K_a=(fx, fy, cx, cy), K_b=(fx, fy, cx, cy))
    np.testing.assert_allclose(got.q, same.q, atol=1e-6)
    no_exif = _relpose.Estimator(method="features", threads=2, exif=False)
    assert no_exif.estimate(a, b).intrinsics in UNKNOWN_FOCAL
    # K for a crop (another aspect ratio) is refused, naming the image and the sizes
    table.write_text("image,fx,fy,cx,cy,width,height\na.jpg,900,900,191,191,768,500\n")
    crop = _relpose.Estimator(method="features", threads=2, intrinsics_file=table)
    with pytest.raises(errors.GeometryError, match=r"a\.jpg.*768x500.*384x384"):
        crop.estimate(a, b, K_b=k_a)
    table.write_text("image,fx,fy,cx,cy\na.jpg,-1,900,191,191\n")
    with pytest.raises(errors.RecordsError, match="line 2"):
        _relpose.Estimator(method="features", intrinsics_file=table)


def test_estimate_pairs_on_a_real_list_with_a_broken_image(
    two_stage: _relpose.Estimator, data: Path, tmp_path: Path
) -> None:
    scene = relpose.datasets.load(data / "dtu_scan24_384" / "scan24_par.txt")
    pairs = scene.pairs(min_overlap=0.7)[:3]
    recs = two_stage.estimate_pairs(pairs)
    assert [r["method"] for r in recs] == ["two-stage:default"] * 3
    assert all(r["intrinsics"] == "pair_list" and r["source"] == "matches" for r in recs), recs
    assert all(r["roe_deg"] < 5.0 for r in recs), recs
    # a list file: relative image paths against its folder, as relpose infer --pairs
    shutil.copytree(data / "dtu_scan24_384" / "images", tmp_path / "images")
    rel = [
        dict(
            p,
            image_a=f"images/{Path(p['image_a']).name}",
            image_b=f"images/{Path(p['image_b']).name}",
        )
        for p in pairs
    ]
    (tmp_path / rel[0]["image_b"]).write_bytes(b"junk")
    listed = tmp_path / "pairs.json"
    listed.write_text(__import__("json").dumps(rel))
    with pytest.raises(errors.ImageError):
        two_stage.estimate_pairs(listed)
    kept = two_stage.estimate_pairs(listed, keep_going=True)
    broken = rel[0]["image_b"]
    assert [r["failed"] for r in kept] == [broken in (p["image_a"], p["image_b"]) for p in rel], (
        kept
    )


@pytest.mark.parametrize("method", ["cnn", "features", "two-stage"])
def test_pair_lists_give_the_clis_records(
    method: str, cli: Path, data: Path, tmp_path: Path
) -> None:
    # one pipeline: the same list and options through `relpose infer --pairs` and
    # Estimator.estimate_pairs give the same records, field for field (but the time); one pair
    # without K takes the path without intrinsics
    scene = relpose.datasets.load(data / "dtu_scan24_384" / "scan24_par.txt")
    pairs = scene.pairs(min_overlap=0.5)[:4]
    pairs[1] = {k: v for k, v in pairs[1].items() if k not in ("k_a", "k_b")}
    listed = tmp_path / "pairs.json"
    listed.write_text(json.dumps(pairs))
    out = tmp_path / "estimates.json"
    subprocess.run(
        [cli, "infer", "--pairs", listed, "--method", method, "--threads", "2", "--out", out],
        capture_output=True,
        check=True,
    )
    by_cli = json.loads(out.read_text())
    by_python = _relpose.Estimator(method=method, threads=2).estimate_pairs(listed)
    assert len(by_cli) == len(by_python) == 4
    for c, p in zip(by_cli, by_python):
        c.pop("time_ms")
        p.pop("time_ms")
        assert c == p


def test_large_images_are_detected_at_the_working_resolution(
    two_stage: _relpose.Estimator, tmp_path: Path
) -> None:
    # the example pair at 5 times its size (1920x1920, above the 1600-pixel working
    # resolution) with K scaled alike: downscaled for XFeat, keypoints and the inlier threshold
    # scaled back, the same pose as at the stored size
    k_a, k_b = _example_k()
    big = []
    for src in (EXAMPLE_A, EXAMPLE_B):
        image = Image.open(src)
        path = tmp_path / src.name
        image.resize((image.width * 5, image.height * 5), Image.Resampling.BICUBIC).save(path)
        big.append(path)
    scale = np.diag([5.0, 5.0, 1.0])
    small = two_stage.estimate(EXAMPLE_A, EXAMPLE_B, K_a=k_a, K_b=k_b)
    large = two_stage.estimate(big[0], big[1], K_a=scale @ k_a, K_b=scale @ k_b)
    assert small.source == large.source == "matches", (small, large)
    assert large.inliers >= 0.5 * small.inliers, (small.inliers, large.inliers)
    assert relpose.metrics.rotation_error_deg(large.q, small.q) < 2.0
    assert relpose.metrics.rotation_error_deg(large.q, _example_pair()["q"]) < 5.0


def test_two_stage_options_are_the_clis(cli: Path) -> None:
    # the CLI's --keypoints / --max-keypoints / --min-inliers, as keywords: more inliers
    # asked for than any pose has hands every pose to the CNN, as `--min-inliers` does
    strict = _relpose.Estimator(method="two-stage", threads=2, min_inliers=1_000_000)
    assert strict.estimate(EXAMPLE_A, EXAMPLE_B).source == "cnn"
    small = _relpose.Estimator(
        method="two-stage", threads=2, keypoints=256, max_keypoints=256, feature_max_side=None
    )
    e = small.estimate(EXAMPLE_A, EXAMPLE_B)
    out = subprocess.run(
        [
            cli,
            "infer",
            EXAMPLE_A,
            EXAMPLE_B,
            "--json",
            "--keypoints",
            "256",
            *("--max-keypoints", "256"),
            *("--feature-max-side", "0"),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    record = json.loads(out.stdout)
    assert (e.source, e.inliers) == (record["source"], record["inliers"])
    np.testing.assert_allclose(e.q, record["q"], atol=1e-6)
    bad = {"keypoints": 0, "min_match_score": 1.5, "feature_max_side": 16}
    for (name, value), says in zip(bad.items(), ("keypoints", "min_match_score", "max_side")):
        with pytest.raises(ValueError, match=says):
            _relpose.Estimator(method="two-stage", **{name: value})


def test_a_focal_length_estimated_from_matches_is_finite(two_stage: _relpose.Estimator) -> None:
    # Without K this DTU pair's shared-focal refinement ran off to an infinite focal length,
    # which became the record's k_a and stopped `relpose eval` when it wrote the estimates.
    images = FIXTURES / "data" / "dtu_scan24_384" / "images"
    e = two_stage.estimate(images / "000016.png", images / "000022.png")
    assert e.source == "matches" and e.intrinsics != "given"
    for k in (e.K_a, e.K_b):
        assert k is not None and np.isfinite(k).all()
        assert 0.05 * 384 <= k[0, 0] <= 100 * 384 and k[0, 0] == k[1, 1]
