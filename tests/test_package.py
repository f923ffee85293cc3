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
