"""The `import relpose` API as a user meets it: the default model, input kinds, bad inputs,
thread safety and parity with the CLI's --json output, on the bundled real DTU pair."""

import json
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import relpose
from relpose import errors

EXAMPLE = Path(__file__).resolve().parent.parent / "data" / "example"
A = EXAMPLE / "dtu_scan24_000.png"
B = EXAMPLE / "dtu_scan24_010.png"


@pytest.fixture(scope="module")
def est() -> relpose.Estimator:
    return relpose.Estimator(method="cnn")


def close(p: relpose.RelativePose, q: relpose.RelativePose, atol: float = 1e-5) -> None:
    np.testing.assert_allclose(p.q, q.q, atol=atol)
    np.testing.assert_allclose(p.t, q.t, atol=atol)


def test_python_equals_cli_json(est, cli):
    out = subprocess.run(
        [cli, "infer", "--method", "cnn", A, B, "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    record = json.loads(out.stdout)
    pose = est.estimate(A, B)
    np.testing.assert_allclose(pose.q, record["q"], atol=1e-6)
    np.testing.assert_allclose(pose.t, record["t"], atol=1e-6)


def test_the_default_method_is_the_clis(cli):
    # relpose.Estimator() and `relpose infer A B` both run two-stage, to the same record
    out = subprocess.run([cli, "infer", A, B, "--json"], capture_output=True, text=True, check=True)
    record = json.loads(out.stdout)
    default = relpose.Estimator()
    pose = default.estimate(A, B)
    assert default.method == "two-stage" and pose.method == record["method"] == "two-stage:default"
    assert (pose.source, pose.intrinsics) == (record["source"], record["intrinsics"])
    np.testing.assert_allclose(pose.q, record["q"], atol=1e-6)
    np.testing.assert_allclose(pose.t, record["t"], atol=1e-6)
    # a repr in Python's spelling (no Rust Some(...))
    shown = repr(pose)
    assert "Some(" not in shown and shown.startswith("PoseEstimate(method='two-stage:default', ")
    assert f"source='{record['source']}'" in shown and f"confidence={pose.confidence:.3f}" in shown
    # the CNN alone: no source, its fitted confidence (a probability, low on unseen scenes)
    alone = relpose.Estimator(method="cnn").estimate(A, B)
    assert f"source=None, confidence={alone.confidence:.3f}" in repr(alone)
    assert 0.0 < alone.confidence < 0.5


def test_every_option_gives_the_clis_record(cli):
    # the CLI and Python build the same core configuration: non-default options, one record
    flags = ["--matcher", "mnn", "--keypoints", "512", "--max-keypoints", "768"]
    flags += ["--feature-max-side", "320", "--focal-support", "0.8", "--prior-focal", "1.2"]
    out = subprocess.run(
        [cli, "infer", A, B, "--json", *flags], capture_output=True, text=True, check=True
    )
    record = json.loads(out.stdout)
    est = relpose.Estimator(
        matcher="mnn",
        keypoints=512,
        max_keypoints=768,
        feature_max_side=320,
        focal_support=0.8,
        prior_focal=1.2,
    )
    got = dict(est.estimate(A, B).record)
    assert got.pop("time_ms") >= 0 and record.pop("time_ms") >= 0
    for key in ("q", "t"):
        np.testing.assert_allclose(got.pop(key), record.pop(key), atol=1e-6)
    shared = {k: record[k] for k in got if k in record}
    assert {"method", "source", "inliers", "intrinsics", "confidence"} <= set(shared), shared
    assert {k: got[k] for k in shared} == shared
    assert got["intrinsics"] in ("cnn_focal", "shared_focal", "prior_focal"), got


def test_the_same_image_twice_is_flagged():
    # the rotation (none) is determined, the translation direction is not: said, and the
    # confidence is low; a real pair is not flagged so
    est = relpose.Estimator()
    same = est.estimate(A, A)
    assert (same.source, same.degeneracy) == ("matches", "pure_rotation"), same
    assert same.confidence <= 0.2 and same.rotation_deg < 0.1
    assert same.record["degeneracy"] == "pure_rotation"
    assert est.estimate(A, B).degeneracy != "pure_rotation"


def test_only_the_methods_networks_are_loaded():
    # features runs no CNN: what needs one says so instead of loading it behind the user's back
    features = relpose.Estimator(method="features")
    assert features.info["arch"] is None and features.info["runtime"]
    assert repr(features) == "Estimator(method='features', source=None, arch=None)"
    for call in (
        lambda: features.embed(A),
        lambda: features.embed_batch([A]),
        lambda: features.prepare(A),
    ):
        with pytest.raises(ValueError, match="loads no CNN"):
            call()
    assert relpose.Estimator(method="cnn").info["arch"]


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("matcher", "sift", "mnn or lighterglue"),
        ("focal_support", 0.0, "min_focal_support"),
        ("focal_support", 1.5, "min_focal_support"),
        ("prior_focal", float("nan"), "prior_focal"),
        ("prior_focal", 100.0, "prior_focal"),
        ("match_threshold", 1.0, "min_score"),
    ],
)
def test_bad_options_are_value_errors(option, value, message):
    with pytest.raises(ValueError, match=message):
        relpose.Estimator(method="features", **{option: value})


def test_input_kinds_agree(est):
    ref = est.estimate(A, B)
    a = np.asarray(Image.open(A).convert("RGB"))
    b = np.asarray(Image.open(B).convert("RGB"))
    close(est.estimate(a, b), ref)
    close(est.estimate(Image.open(A), Image.open(B)), ref)
    close(est.estimate(a.astype(np.float32) / 255, b.astype(np.float64) / 255), ref)
    # RGBA (alpha dropped) and non-contiguous views give the same result.
    rgba = np.concatenate([a, np.full((*a.shape[:2], 1), 255, np.uint8)], axis=2)
    close(est.estimate(rgba, b), ref)
    wide = np.zeros((a.shape[0], a.shape[1] * 2, 3), np.uint8)
    wide[:, ::2] = a
    view = wide[:, ::2]
    assert not view.flags["C_CONTIGUOUS"]
    close(est.estimate(view, b), ref)
    # Grey images are accepted (and differ from colour ones).
    grey = np.asarray(Image.open(A).convert("L"))
    assert est.estimate(grey, b).q.shape == (4,)


def test_bad_inputs_raise_typed_errors(est, tmp_path):
    b = np.asarray(Image.open(B).convert("RGB"))
    with pytest.raises(FileNotFoundError) as e:
        est.estimate(tmp_path / "missing.png", B)
    assert isinstance(e.value, errors.RelposeError) and "missing.png" in str(e.value)
    with pytest.raises(ValueError):
        est.estimate(np.zeros((0, 0, 3), np.uint8), b)
    with pytest.raises(ValueError):
        est.estimate(np.zeros((10, 10, 2), np.uint8), b)
    with pytest.raises(errors.ImageError):
        est.estimate(np.full((10, 10, 3), 2.0, np.float32), b)
    with pytest.raises(TypeError):
        est.estimate(np.zeros((10, 10, 3), np.int64), b)
    with pytest.raises(TypeError):
        est.estimate(42, b)
    bad = tmp_path / "not_an_image.png"
    bad.write_text("hello")
    with pytest.raises(errors.ImageError):
        est.estimate(bad, B)
    with pytest.raises(FileNotFoundError):
        relpose.Estimator(tmp_path / "no_model")


def test_threads_share_an_estimator(est):
    images = [np.asarray(Image.open(p).convert("RGB")) for p in (A, B)]
    expected = est.estimate(*images)
    results: list = []

    def work():
        for _ in range(3):
            results.append(est.estimate(*images))

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 6
    for r in results:
        close(r, expected, atol=1e-6)


def test_batch_and_embeddings(est):
    batch = est.estimate_batch([(A, B), (B, A)])
    close(batch[0], est.estimate(A, B))
    ea, eb = est.embed(A), est.embed(B)
    close(est.estimate_embedded(ea, eb), batch[0])


def test_error_hierarchy_matches_builtins():
    assert issubclass(errors.DatasetError, ValueError)
    assert issubclass(errors.DatasetNotFoundError, FileNotFoundError)
    assert issubclass(errors.ModelError, RuntimeError)
    for name in errors.__all__:
        assert issubclass(getattr(errors, name), errors.RelposeError)


def test_the_estimators_signature_shows_the_defaults_it_uses() -> None:
    # The text signature is written out by hand (pyo3 shows Some(1600) as ...): its defaults,
    # passed explicitly, must give what no arguments give.
    import inspect

    params = inspect.signature(relpose.Estimator).parameters
    assert all(p.default is not Ellipsis for p in params.values())
    assert params["feature_max_side"].default == 1600
    defaults = {name: p.default for name, p in params.items()}
    implicit = relpose.Estimator(threads=2).estimate(A, B).record
    explicit = relpose.Estimator(**(defaults | {"threads": 2})).estimate(A, B).record
    implicit.pop("time_ms")
    explicit.pop("time_ms")
    assert explicit == implicit
    assert relpose.Estimator(**(defaults | {"threads": 2, "feature_max_side": None}))


def test_anything_with_array_is_an_image() -> None:
    # An object numpy views as an array (a CPU torch tensor, a dask array) is taken by the
    # array rules: the same record as the array itself.
    class Wrapped:
        def __init__(self, a: np.ndarray) -> None:
            self.a = a

        def __array__(self, dtype=None, copy=None) -> np.ndarray:
            return self.a

    a, b = np.asarray(Image.open(A)), np.asarray(Image.open(B))
    est = relpose.Estimator(method="cnn", threads=2)
    direct = est.estimate(a, b).record
    wrapped = est.estimate(Wrapped(a), Wrapped(b)).record
    direct.pop("time_ms")
    wrapped.pop("time_ms")
    assert wrapped == direct
    torch = pytest.importorskip("torch")
    tensor = est.estimate(torch.from_numpy(a.copy()), torch.from_numpy(b.copy())).record
    tensor.pop("time_ms")
    assert tensor == direct
    with pytest.raises(TypeError, match="__array__"):
        est.estimate(object(), b)


def test_bgr_arrays_give_the_rgb_result() -> None:
    # OpenCV's channel order, said with channels="bgr": the record of the RGB array; a path is
    # read as it is; anything but rgb/bgr is refused.
    a, b = np.asarray(Image.open(A)), np.asarray(Image.open(B))
    est = relpose.Estimator(method="cnn", threads=2)
    rgb = est.estimate(a, b).record
    bgr = est.estimate(a[..., ::-1], b[..., ::-1], channels="bgr").record
    path = est.estimate(A, B, channels="bgr").record
    for r in (rgb, bgr, path):
        r.pop("time_ms")
        r.pop("image_a")
        r.pop("image_b")
    assert bgr == rgb == path
    assert np.array_equal(est.embed(a[..., ::-1].copy(), channels="bgr"), est.embed(a))
    with pytest.raises(ValueError, match="channels must be 'rgb' or 'bgr'"):
        est.estimate(a, b, channels="RGBA")
