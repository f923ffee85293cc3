"""Dataset readers and pairs through the Python package, on the real data in tests/fixtures/data."""

import json
import subprocess

import numpy as np
import pytest

from relpose import datasets
from relpose.errors import DatasetError, DatasetNotFoundError, PairsError


def test_dtu_rig_known_values(data):
    rig = datasets.load_dtu_rig(data / "dtu_calibration" / "cal18", positions=49)
    assert len(rig) == 49
    k = rig[0].K
    assert k[0, 0] == pytest.approx(2892.33, abs=0.01)
    assert k[1, 1] == pytest.approx(2883.18, abs=0.01)
    assert (k[0, 2], k[1, 2]) == pytest.approx((823.205, 619.071), abs=1e-3)
    np.testing.assert_allclose(rig[0].center, [190.8, -1.2, 24.3], atol=0.5)
    # x_cam = R x + t: the centre maps to the origin.
    v = rig[0]
    np.testing.assert_allclose(v.R @ v.center + v.t, 0, atol=1e-9)
    assert (v.width, v.height) == (1600, 1200)
    bundled = datasets.load_dtu_rig(positions=64)
    assert len(bundled) == 64
    np.testing.assert_allclose(bundled[0].K, k)


def test_pairs_match_between_python_and_cli(data, cli):
    rig = datasets.load_dtu_rig(data / "dtu_calibration" / "cal18", positions=49)
    assert len(rig.pairs(min_overlap=0.0)) == 1176
    py = rig.pairs()
    out = subprocess.run(
        [cli, "pairs", "--rig", data / "dtu_calibration" / "cal18", "--positions", "49"],
        capture_output=True,
        check=True,
        text=True,
    )
    assert py == json.loads(out.stdout)
    assert all(p["overlap"] >= datasets.DEFAULT_MIN_OVERLAP for p in py)
    with pytest.raises(PairsError):
        rig.pairs(min_overlap=2.0)
    with pytest.raises(ValueError):
        rig.pairs(near=1.0)


def test_middlebury_and_detection(data):
    dino = datasets.load(data / "dino_sparse_ring")
    assert dino.name == "dinoSR" and len(dino) == 16
    assert dino[0].image.name == "dinoSR0001.png"
    scan = datasets.load_middlebury(data / "dtu_scan24_384" / "scan24_par.txt")
    assert (scan[0].width, scan[0].height) == (384, 384)


def test_errors_are_typed(tmp_path):
    with pytest.raises(DatasetNotFoundError) as e:
        datasets.load(tmp_path)
    assert "looked for" in str(e.value)
    assert isinstance(e.value, FileNotFoundError)
    bad = tmp_path / "x_par.txt"
    bad.write_text("1\na.png 1 2 3\n")
    with pytest.raises(DatasetError, match=r"x_par.txt:2"):
        datasets.load_middlebury(bad)
    with pytest.raises(FileNotFoundError):
        datasets.load_bundler(tmp_path / "missing")


def test_read_pairs_resolves_relative_images_like_the_cli(tmp_path, cli):
    from relpose import _relpose
    from relpose.baselines.records import read_pairs

    out = tmp_path / "lists" / "p.json"  # the folder does not exist yet: the CLI creates it
    subprocess.run(
        [str(cli), "pairs", "--rig", "--positions", "49", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    pairs = json.loads(out.read_text())
    pairs[0]["image_a"], pairs[0]["image_b"] = "a.png", "/abs/b.png"
    out.write_text(json.dumps(pairs))
    got = _relpose.read_pairs(out, images_dir=tmp_path / "imgs")[0]
    assert (got["image_a"], got["image_b"]) == (str(tmp_path / "imgs" / "a.png"), "/abs/b.png")
    assert _relpose.read_pairs(out)[0]["image_a"] == "a.png"
    assert read_pairs(out)[0]["image_a"] == str((tmp_path / "lists" / "a.png").resolve())
