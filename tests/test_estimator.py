"""The Estimator binding on the tiny random fixture model: shapes, caching, errors."""

import os
import shutil
import signal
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
    return _relpose.Estimator(TINY, threads=1, batch_size=2)


def test_info_and_default_model() -> None:
    e = _relpose.Estimator(TINY, threads=1)
    assert e.info["input_size"] == (64, 48)
    assert e.info["metadata"]["relpose.format"] == "1"
    default = _relpose.Estimator(None, threads=1)
    assert default.info["source"] == "embedded default"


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
    e = _relpose.Estimator(None, batch_size=4)  # the embedded model: tens of ms per image
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, size=(9, 48, 64, 3), dtype=np.uint8)
    start = time.perf_counter()
    e.estimate_batch([(base[0], base[1]), (base[2], base[3]), (base[4], base[5])])
    per_image = (time.perf_counter() - start) / 6
    # Enough distinct images (views of `base` are distinct objects) for >= 10 s of work.
    n = int(min(max(10.0 / per_image, 200), 20000))
    views = [base[k % 9] for k in range(n)]
    pairs = [(views[k], views[k + 1]) for k in range(0, n - 1, 2)]
    main = threading.main_thread().ident
    assert main is not None
    timer = threading.Timer(0.5, signal.pthread_kill, (main, signal.SIGINT))
    start = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            e.estimate_batch(pairs)
    finally:
        timer.cancel()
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
    est = _relpose.Estimator(TINY, threads=256)
    assert est.info["arch"]
