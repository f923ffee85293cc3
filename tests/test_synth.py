"""The synthetic generator seen from Python: array contract, determinism, and geometry
checked the way a user would, with OpenCV SIFT + five-point RANSAC + recoverPose.

ROE and RTE are computed here from their definitions (ROE = 2 acos|<q_est, q_gt>|,
RTE = acos<t_est, t_gt>, degrees) because the metrics binding may not exist yet; this is
test code only.
"""

from __future__ import annotations

import numpy as np
import pytest

from relpose import _relpose

cv2 = pytest.importorskip("cv2")

SIZE = (640, 480)


def textures_dir() -> str | None:
    try:
        import skimage
    except ImportError:
        return None
    return str(skimage.data_dir)


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Hamilton (w, x, y, z) with w >= 0 from a rotation matrix (Shepperd's method)."""
    m = r
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def roe_deg(q_est: np.ndarray, q_gt: np.ndarray) -> float:
    return float(np.degrees(2.0 * np.arccos(np.clip(abs(q_est @ q_gt), 0.0, 1.0))))


def rte_deg(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(t_est @ t_gt / np.linalg.norm(t_est), -1.0, 1.0))))


SIFT = cv2.SIFT_create(4000)


def estimate(image_a, image_b, k_a, k_b):
    """SIFT + ratio test + five-point MAGSAC + recoverPose; None when it cannot even try."""
    ga = cv2.cvtColor(image_a, cv2.COLOR_RGB2GRAY)
    gb = cv2.cvtColor(image_b, cv2.COLOR_RGB2GRAY)
    ka_pts, da = SIFT.detectAndCompute(ga, None)
    kb_pts, db = SIFT.detectAndCompute(gb, None)
    if da is None or db is None or len(ka_pts) < 8 or len(kb_pts) < 8:
        return None
    knn = cv2.BFMatcher().knnMatch(da, db, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    if len(good) < 8:
        return None
    xa = np.float64([ka_pts[g.queryIdx].pt for g in good])
    xb = np.float64([kb_pts[g.trainIdx].pt for g in good])
    # SIFT repeats keypoints with several orientations: duplicates make minimal samples degenerate.
    _, keep = np.unique(np.round(np.c_[xa, xb], 1), axis=0, return_index=True)
    keep = np.sort(keep)
    xa, xb = xa[keep], xb[keep]
    if len(xa) < 8:
        return None
    # The two cameras' intrinsics differ slightly: undistort each with its own K, then use
    # a common virtual focal so that the threshold is in pixels.
    f = float(k_a[0, 0])
    na = cv2.undistortPoints(xa.reshape(-1, 1, 2), k_a, None).reshape(-1, 2) * f
    nb = cv2.undistortPoints(xb.reshape(-1, 1, 2), k_b, None).reshape(-1, 2) * f
    cv2.setRNGSeed(0)
    try:
        e, mask = cv2.findEssentialMat(
            na, nb, focal=f, pp=(0.0, 0.0), method=cv2.USAC_MAGSAC, prob=0.9999, threshold=1.0
        )
    except cv2.error:
        return None
    if e is None or e.shape != (3, 3):
        return None
    _, r, t, _ = cv2.recoverPose(e, na, nb, focal=f, pp=(0.0, 0.0), mask=mask)
    return quat_from_matrix(r), t.ravel()


def success_rate(
    family: str, rig: str, textureless: float
) -> tuple[float, list[tuple[float, float]], int]:
    """Share of well-posed pairs (rotation <= 40 deg, baseline >= 0.1 of the viewing
    distance) whose ROE and RTE are both under 2 degrees, over seeds 1-3."""
    errors: list[tuple[float, float]] = []
    for seed in (1, 2, 3):
        d = _relpose.synth_pairs(
            seed,
            0,
            8,
            *SIZE,
            family=family,
            rig=rig,
            textureless_share=textureless,
            textures_dir=textures_dir(),
        )
        for i in range(8):
            if d["rotation_deg"][i] > 40 or d["baseline"][i] < 0.1:
                continue
            est = estimate(d["image_a"][i], d["image_b"][i], d["k_a"][i], d["k_b"][i])
            if est is None:
                errors.append((180.0, 180.0))
            else:
                errors.append((roe_deg(est[0], d["q"][i]), rte_deg(est[1], d["t"][i])))
    ok = sum(1 for roe, rte in errors if roe < 2.0 and rte < 2.0)
    return ok / max(len(errors), 1), errors, len(errors)


def test_arrays_follow_the_contract():
    d = _relpose.synth_pairs(5, 10, 3, 160, 120, family="mixed", rig="random")
    assert d["image_a"].shape == (3, 120, 160, 3) and d["image_a"].dtype == np.uint8
    assert d["image_b"].shape == (3, 120, 160, 3)
    assert d["q"].shape == (3, 4) and np.all(d["q"][:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(d["q"], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d["t"], axis=1), 1.0, atol=1e-12)
    assert d["k_a"].shape == (3, 3, 3) and d["pose_a"].shape == (3, 3, 4)
    assert d["textured"].dtype == np.bool_
    assert list(d["index"]) == [10, 11, 12]
    assert len(d["rig"]) == 3 and set(d["family"]) <= {"object", "free"}
    # The relative pose is the one of the two poses: R = R_b R_a^T, t ~ t_b - R t_a.
    for i in range(3):
        ra, ta = d["pose_a"][i][:, :3], d["pose_a"][i][:, 3]
        rb, tb = d["pose_b"][i][:, :3], d["pose_b"][i][:, 3]
        r = rb @ ra.T
        assert roe_deg(quat_from_matrix(r), d["q"][i]) < 1e-5
        t = tb - r @ ta
        np.testing.assert_allclose(t / np.linalg.norm(t), d["t"][i], atol=1e-9)
        assert (
            abs(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))) - d["rotation_deg"][i])
            < 1e-6
        )


def test_samples_are_deterministic_in_seed_and_index():
    a = _relpose.synth_pairs(3, 0, 4, 96, 72)
    b = _relpose.synth_pairs(3, 2, 2, 96, 72)
    np.testing.assert_array_equal(a["image_a"][2:], b["image_a"])
    np.testing.assert_array_equal(a["q"][2:], b["q"])
    c = _relpose.synth_pairs(4, 0, 4, 96, 72)
    assert not np.array_equal(a["image_a"], c["image_a"])


# (highlights need the light's mirror direction in view: most object scenes, some streets)
@pytest.mark.parametrize(("option", "family"), [("photo_effects", "free"), ("specular", "object")])
def test_photo_effects_and_highlights_change_pixels_not_poses(option: str, family: str):
    plain = _relpose.synth_pairs(5, 0, 6, 96, 72, family=family)
    photo = _relpose.synth_pairs(5, 0, 6, 96, 72, family=family, **{option: True})
    for key in ("q", "t", "k_a", "k_b", "pose_a", "baseline"):
        np.testing.assert_array_equal(plain[key], photo[key])
    changed = [not np.array_equal(a, b) for a, b in zip(plain["image_a"], photo["image_a"])]
    assert sum(changed) >= 4, changed
    # deterministic too
    again = _relpose.synth_pairs(5, 0, 6, 96, 72, family=family, **{option: True})
    np.testing.assert_array_equal(photo["image_a"], again["image_a"])


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="family"):
        _relpose.synth_pairs(0, 0, 1, family="room")
    with pytest.raises(ValueError, match="rig"):
        _relpose.synth_pairs(0, 0, 1, rig="dtu50")
    with pytest.raises(ValueError, match="size"):
        _relpose.synth_pairs(0, 0, 1, 0, 10)
    with pytest.raises(ValueError, match="textureless_share"):
        _relpose.synth_pairs(0, 0, 1, textureless_share=2.0)
    with pytest.raises(FileNotFoundError):
        _relpose.synth_pairs(0, 0, 1, textures_dir="/nonexistent/folder")


@pytest.mark.parametrize(
    ("family", "rig"), [("object", "cap"), ("object", "dtu49"), ("free", "random")]
)
def test_sift_recovers_textured_pairs_and_fails_on_textureless_ones(family: str, rig: str):
    textured, t_errors, n_textured = success_rate(family, rig, 0.0)
    assert n_textured >= 6, f"only {n_textured} well-posed pairs"
    # Most textured pairs come out within 2 degrees (ROE and RTE).
    median_roe = float(np.median([e[0] for e in t_errors]))
    median_rte = float(np.median([e[1] for e in t_errors]))
    assert textured >= 0.5, f"{family}/{rig}: only {textured:.0%} within 2 deg: {t_errors}"
    assert median_roe < 2.0 and median_rte < 2.0, (median_roe, median_rte)
    # The same scenes without texture: the pipeline fails or degrades.
    flat, f_errors, _ = success_rate(family, rig, 1.0)
    assert flat <= 0.15 and flat < textured - 0.35, (
        f"{family}/{rig}: textureless {flat:.0%} vs textured {textured:.0%}"
    )
    assert float(np.median([e[1] for e in f_errors])) > 10.0


def test_rendering_releases_the_gil():
    import threading
    import time

    _relpose.synth_pairs(0, 0, 1, 64, 48)  # builds and caches the texture bank
    done = threading.Event()

    def work():
        _relpose.synth_pairs(0, 0, 24, 227, 227)
        done.set()

    worker = threading.Thread(target=work)
    ticks = 0
    worker.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    worker.join()
    # With the GIL held for the whole render this loop could not run at all meanwhile.
    assert ticks > 20, ticks


def test_sizes_and_batches_beyond_the_limits_raise():
    for width, height in [(100_000, 227), (20_000, 20_000)]:
        with pytest.raises(ValueError, match="too large"):
            _relpose.synth_pairs(0, 0, 1, width, height)
    with pytest.raises(ValueError, match="fewer pairs"):
        _relpose.synth_pairs(0, 0, 10**9, 227, 227)
    with pytest.raises(ValueError, match="start"):
        _relpose.synth_pairs(0, 2**64 - 1, 2, 32, 24)


def test_hostile_arguments_raise_errors_not_panics():
    """pyo3's PanicException derives from BaseException: `pytest.raises(Exception)` does not
    catch it, so a panic fails this test."""
    invalid = [
        dict(width=65_536, height=1),
        dict(supersample=0),
        dict(supersample=100),
        dict(photo_share=float("nan")),
        dict(textureless_share=-1e-9),
        dict(width=-1),
        dict(start=2**64 - 1, count=2, width=8, height=6),
        dict(count=-1),
    ]
    for kwargs in invalid:
        with pytest.raises(Exception):  # noqa: B017 - any error, as long as not a panic
            _relpose.synth_pairs(**{"seed": 0, "start": 0, "count": 1, **kwargs})
    # The edges themselves work: a 1 x 65535 column, the last sample index.
    d = _relpose.synth_pairs(0, 0, 1, 1, 65_535, supersample=1)
    assert d["image_a"].shape == (1, 65_535, 1, 3)
    d = _relpose.synth_pairs(0, 2**64 - 1, 1, 8, 6, family="free")
    assert d["index"].dtype == np.uint64 and int(d["index"][0]) == 2**64 - 1


def pose_of(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K, R, t of a projection matrix P = K [R | t] (OpenCV's decomposition)."""
    k, r, c, *_ = cv2.decomposeProjectionMatrix(p)
    k = k / k[2, 2]
    c = c[:3, 0] / c[3, 0]
    return k, r, -r @ c


def test_written_dtu_scans_work_with_opencv_as_they_are(cli, tmp_path):
    """`relpose synth --out` writes P for the images it writes: OpenCV's five-point pose
    from SIFT matches with those K is within a degree or two of the pose the files give.
    (The matrices for DTU's 1600x1200 that were written before, used with these 400x300
    images, gave median errors of 57 degrees (ROE) and 30 degrees (RTE).)"""
    import subprocess

    out = tmp_path / "scan"
    subprocess.run(
        [cli, "synth", "--out", out, "--rig", "dtu49", "--size", "400x300", "--seed", "2"],
        check=True,
        capture_output=True,
    )
    calib = out / "Calibration" / "cal18"
    images = out / "Rectified" / "scan1"

    def view(pos: int):
        p = np.loadtxt(calib / f"pos_{pos:03}.txt")
        assert p.shape == (3, 4)
        img = cv2.cvtColor(
            cv2.imread(str(images / f"rect_{pos:03}_3_r5000.png")), cv2.COLOR_BGR2RGB
        )
        assert img.shape == (300, 400, 3)
        return (*pose_of(p), img)

    errors = []
    # Neighbours along the DTU rig's rows, 1 to 3 positions apart.
    for a, b in [(1, 3), (5, 7), (12, 14), (20, 23), (25, 27), (30, 33), (40, 42), (45, 47)]:
        ka, ra, ta, ia = view(a)
        kb, rb, tb, ib = view(b)
        # The principal point lies in the image written (it was near 800, 600 for 1600x1200).
        assert 0 < ka[0, 2] < 400 and 0 < ka[1, 2] < 300, ka
        r = rb @ ra.T
        t = tb - r @ ta
        est = estimate(ia, ib, ka, kb)
        assert est is not None, (a, b)
        errors.append(
            (roe_deg(est[0], quat_from_matrix(r)), rte_deg(est[1], t / np.linalg.norm(t)))
        )
    # Measured (2026-12-15): medians 0.59 and 0.78 degrees; 6 of 8 pairs within 2 degrees.
    roe, rte = np.median(np.array(errors), axis=0)
    assert roe < 1.5 and rte < 2.0, errors
    assert sum(1 for e in errors if e[0] < 2.0) >= 5, errors
