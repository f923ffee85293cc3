"""The Estimator binding on the tiny random fixture model: shapes, caching, errors."""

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
