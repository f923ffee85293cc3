"""Dataset readers and pairs through the Python package, on the real data in tests/fixtures/data."""

import json
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from relpose import _relpose, datasets, metrics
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


def _write_par(
    tmp_path: Path, views: list[tuple[np.ndarray, np.ndarray]], count: int | None = None
):
    """A Middlebury par file of views (R, t) with one 64x48 image each."""
    from PIL import Image

    k = [100, 0, 31.5, 0, 100, 23.5, 0, 0, 1]
    lines = [str(len(views) if count is None else count)]
    for i, (r, t) in enumerate(views):
        name = f"v{i}.png"
        Image.fromarray(np.full((48, 64, 3), 40 * i, np.uint8)).save(tmp_path / name)
        numbers = [*k, *r.ravel(), *t]
        lines.append(" ".join([name, *(repr(float(x)) for x in numbers)]))
    par = tmp_path / "shared_par.txt"
    par.write_text("\n".join(lines) + "\n")
    return par


def _shared_centre_views() -> list[tuple[np.ndarray, np.ndarray]]:
    """Three views around the origin at distance 5; view 2 is view 0 rolled by 180 degrees
    about its optical axis (the same camera centre), as dino0002/dino0049 of Middlebury."""

    def look(yaw: float) -> np.ndarray:
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])

    roll = np.diag([-1.0, -1.0, 1.0])
    out = []
    for r in (look(0.0), look(0.1), roll @ look(0.0)):
        centre = r.T @ np.array([0, 0, -5.0])
        out.append((r, -r @ centre))
    return out


def test_pairs_without_baseline_are_left_out_with_a_warning(tmp_path):
    # One pair of shared centres used to stop the whole scene with a PairsError.
    scene = datasets.load_middlebury(_write_par(tmp_path, _shared_centre_views()))
    with pytest.warns(UserWarning, match=r"left out 1 pair .*v0-v2"):
        pairs = scene.pairs(min_overlap=0.0)
    assert [(p["index_a"], p["index_b"]) for p in pairs] == [(0, 1), (1, 2)]
    assert all(np.linalg.norm(p["t"]) == pytest.approx(1.0) for p in pairs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no note when every pair has a baseline
        datasets.load_dtu_rig(positions=5).pairs(min_overlap=0.0)


def test_cli_counts_pairs_without_baseline(tmp_path, cli):
    par = _write_par(tmp_path, _shared_centre_views())
    out = subprocess.run(
        [cli, "pairs", par, "--min-overlap", "0"], capture_output=True, text=True, check=True
    )
    assert len(json.loads(out.stdout)) == 2
    assert "left out 1 pair" in out.stderr and "v0-v2" in out.stderr


def test_real_pairs_train_on_scenes_with_shared_centres(tmp_path):
    from relpose.train.data import RealPairs

    _write_par(tmp_path, _shared_centre_views())
    with pytest.warns(UserWarning, match="left out 1 pair"):
        real = RealPairs([tmp_path], min_overlap=0.0)
    assert len(real.pairs) == 2
    batch = real.draw(4, np.random.default_rng(0))
    np.testing.assert_allclose(np.linalg.norm(batch["t"], axis=1), 1.0)


def test_image_counts_are_checked_against_the_file(tmp_path):
    # A count of 1e15 used to size an allocation: the process was killed.
    views = _shared_centre_views()[:2]
    for count in (10**15, 2**64 - 1, 3):
        par = _write_par(tmp_path, views, count=count)
        with pytest.raises(DatasetError, match=f"announces {count} images but 2 lines follow"):
            datasets.load_middlebury(par)
    # The same in an MVSNet pair.txt (its cameras valid, so that pair.txt is what fails).
    from PIL import Image

    mvs = tmp_path / "mvs"
    (mvs / "cams").mkdir(parents=True)
    (mvs / "images").mkdir()
    cam = "extrinsic\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n\nintrinsic\n100 0 32\n0 100 24\n0 0 1\n"
    (mvs / "cams" / "00000000_cam.txt").write_text(cam)
    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(mvs / "images" / "00000000.png")
    (mvs / "pair.txt").write_text("1000000000000000\n0\n1 1 10.0\n")
    with pytest.raises(DatasetError, match="announces 1000000000000000 views but lists 1"):
        datasets.load_mvsnet(mvs)


def test_strecha_fixture_loads_through_load(data):
    scene = datasets.load(data / "strecha_mini")
    assert scene.name == "strecha_mini" and len(scene) == 3
    v = scene[0]
    assert (v.width, v.height) == (384, 256)
    assert v.K[0, 0] == pytest.approx(1379.74 / 4)
    # The camera-to-world R of the file is the transpose of the view's world-to-camera R.
    np.testing.assert_allclose(v.center, [-7.28137, -7.57667, 0.204446], atol=1e-5)
    np.testing.assert_allclose(v.R[2], [-0.887537, -0.449183, -0.102528], atol=1e-5)
    assert len(scene.pairs()) == 3


def _sift_five_point(
    a: Path, b: Path, ka: np.ndarray, kb: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of x_b = R x_a + t by OpenCV SIFT, ratio test, five-point RANSAC, recoverPose."""
    import cv2

    ga, gb = (cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in (a, b))
    sift = cv2.SIFT_create(4000)
    (pa, da), (pb, db) = sift.detectAndCompute(ga, None), sift.detectAndCompute(gb, None)
    matches = cv2.BFMatcher().knnMatch(da, db, k=2)
    good = [m for m, n in matches if m.distance < 0.8 * n.distance]
    xa = cv2.undistortPoints(np.float64([pa[m.queryIdx].pt for m in good]), ka, None)
    xb = cv2.undistortPoints(np.float64([pb[m.trainIdx].pt for m in good]), kb, None)
    e, mask = cv2.findEssentialMat(xa, xb, np.eye(3), cv2.RANSAC, 0.999, 1e-3)
    _, r, t, _ = cv2.recoverPose(e[:3], xa, xb, np.eye(3), mask=mask)
    return r, t.ravel()


def test_strecha_poses_agree_with_sift_five_point(shared):
    # The reader's relative poses of the 10 neighbouring pairs against OpenCV's estimate from
    # the images alone: measured (2-core dev VM, 2026-12-15) ROE median 0.20, max 1.04 degrees;
    # RTE median 0.59, max 2.6 degrees.
    scene = datasets.load(shared / "strecha" / "fountain-P11")
    assert len(scene) == 11
    roe, rte = [], []
    for i in range(len(scene) - 1):
        a, b = scene[i], scene[i + 1]
        r, t = _sift_five_point(a.image, b.image, a.K, b.K)
        gt = _relpose.RelativePose.between(a.R, a.t, b.R, b.t)
        roe.append(metrics.rotation_error_deg(_relpose.RelativePose.from_rt(r, t).q, gt.q))
        rte.append(metrics.translation_angle_error_deg(t, gt.t))
    assert np.median(roe) < 0.5 and max(roe) < 2.0, roe
    assert np.median(rte) < 1.5, rte


def test_strecha_pairs_from_the_cli(shared, cli):
    out = subprocess.run(
        [cli, "pairs", shared / "strecha" / "fountain-P11"],
        capture_output=True,
        text=True,
        check=True,
    )
    pairs = json.loads(out.stdout)
    assert len(pairs) >= 10 and "11 views" in out.stderr
    rel = _relpose.RelativePose(pairs[0]["q"], pairs[0]["t"])
    assert 0 < rel.rotation_deg < 90
