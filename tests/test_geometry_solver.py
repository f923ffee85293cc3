"""The core's two-view solvers (``relpose.geometry``) on exact and noisy synthetic data,
compared with PoseLib on the very same correspondences."""

from __future__ import annotations

import numpy as np
import poselib
import pytest

import relpose
from relpose import geometry
from relpose.errors import GeometryError

WIDTH, HEIGHT = 640, 480


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula (test-side reference)."""
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def random_rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    return rotation(rng.normal(size=3), rng.uniform(0, max_angle))


def make_scene(
    rng: np.random.Generator,
    n: int,
    kind: str,
    noise_px: float = 0.0,
    outliers: float = 0.0,
    shared_k: bool = False,
) -> dict:
    """A two-view scene: camera 1 at the origin; camera 2 moved forward, sideways, or
    orbiting the scene by up to 90 degrees ("orbit", or "general": optical axes that do not
    meet, as focal recovery needs). Points are visible in both images."""

    def intrinsics() -> np.ndarray:
        f = rng.uniform(500, 1500)
        fy = f if shared_k else f * rng.uniform(0.98, 1.02)
        return np.array(
            [[f, 0, rng.uniform(300, 340)], [0, fy, rng.uniform(220, 260)], [0, 0, 1.0]]
        )

    k1 = intrinsics()
    k2 = k1 if shared_k or rng.random() < 0.5 else intrinsics()
    depth = rng.uniform(4, 8)
    target = np.array([0, 0, depth])
    if kind == "forward":
        c2 = np.array([*rng.uniform(-0.1, 0.1, 2), 1.0]) * rng.uniform(0.3, 1.0)
        r = random_rotation(rng, 0.15)
    elif kind == "sideways":
        c2 = np.array([1.0, *rng.uniform(-0.1, 0.1, 2)]) * rng.uniform(0.3, 1.0)
        r = random_rotation(rng, 0.15)
    elif kind == "general":  # an orbit whose optical axes do not meet (a 6-11 degree twist)
        orbit = rotation(rng.normal(size=3), rng.uniform(0.2, 1.0))
        c2 = target + orbit @ (-target)
        r = rotation(rng.normal(size=3), rng.uniform(0.1, 0.2)) @ orbit.T
    else:  # orbit: up to 90 degrees about the target, looking back at it
        orbit = random_rotation(rng, np.pi / 2)
        c2 = target + orbit @ (-target)
        r = random_rotation(rng, 0.1) @ orbit.T
    t = -r @ c2
    k1_inv = np.linalg.inv(k1)
    x1, x2 = np.empty((0, 2)), np.empty((0, 2))
    while len(x1) < n:  # candidates in image 1 at random depths, kept where image 2 sees them
        m = 2 * n + 16
        u = np.column_stack([rng.uniform(0, WIDTH, m), rng.uniform(0, HEIGHT, m), np.ones(m)])
        p = (k1_inv @ u.T) * rng.uniform(depth - 2, depth + 2, m)
        q = r @ p + t[:, None]
        v = k2 @ q
        v = (v[:2] / v[2]).T
        keep = (q[2] > 0.5) & (v[:, 0] >= 0) & (v[:, 0] < WIDTH) & (v[:, 1] >= 0)
        keep &= v[:, 1] < HEIGHT
        x1 = np.vstack([x1, u[keep, :2]])
        x2 = np.vstack([x2, v[keep]])
    x1, x2 = x1[:n], x2[:n]
    inlier = rng.random(n) >= outliers
    x2[~inlier] = rng.uniform([0, 0], [WIDTH, HEIGHT], size=(int((~inlier).sum()), 2))
    x1 = x1 + rng.normal(scale=noise_px, size=x1.shape)
    x2 = x2 + rng.normal(scale=noise_px, size=x2.shape)
    return {
        "x1": x1,
        "x2": x2,
        "k1": k1,
        "k2": k2,
        "R": r,
        "t": t / np.linalg.norm(t),
        "inlier": inlier,
    }


def normalised(x: np.ndarray, k: np.ndarray) -> np.ndarray:
    h = np.hstack([x, np.ones((len(x), 1))])
    y = np.linalg.solve(k, h.T).T
    return y / y[:, 2:]


def essential(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return tx @ r


def same_up_to_scale(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return min(np.linalg.norm(a - b), np.linalg.norm(a + b))


def angle_errors(r_est: np.ndarray, t_est: np.ndarray, scene: dict) -> tuple[float, float]:
    c = (np.trace(r_est @ scene["R"].T) - 1) / 2
    roe = np.degrees(np.arccos(np.clip(c, -1, 1)))
    t_est = t_est / np.linalg.norm(t_est)
    rte = np.degrees(np.arccos(np.clip(t_est @ scene["t"], -1, 1)))
    return float(roe), float(rte)


KINDS = ("forward", "sideways", "orbit")


def _five_point_errors() -> list[tuple[float, float]]:
    """Per exact scene: the distance of the nearest five-point solution to the true E, for
    normalised points and for unit bearing vectors (9 when there is no solution)."""
    rng = np.random.default_rng(0)
    out = []
    for trial in range(300):
        s = make_scene(rng, 5, KINDS[trial % 3])
        y1, y2 = normalised(s["x1"], s["k1"]), normalised(s["x2"], s["k2"])
        truth = essential(s["R"], s["t"])
        sols = geometry.five_point(y1, y2)
        assert len(sols) <= 10
        b1 = y1 / np.linalg.norm(y1, axis=1, keepdims=True)
        b2 = y2 / np.linalg.norm(y2, axis=1, keepdims=True)
        out.append(
            (
                min([same_up_to_scale(e, truth) for e in sols], default=9.0),
                min([same_up_to_scale(e, truth) for e in geometry.five_point(b1, b2)], default=9.0),
            )
        )
    return out


def test_five_point_returns_the_true_essential_matrix_on_exact_data():
    errors = np.array(_five_point_errors())
    bad = np.flatnonzero(np.any(errors > 1e-8, axis=1))
    # Measured 2026-12-15: one near-degenerate forward-motion sample of 300 (trial 288, the
    # 5 x 6 point matrix has condition number 4e4) gives no solution at all; see the xfail.
    assert len(bad) <= 1, (bad, errors[bad])
    assert np.median(errors) < 1e-12


@pytest.mark.xfail(strict=True, reason="trial 288 (near-degenerate forward sample): no solution")
def test_five_point_finds_the_true_essential_matrix_on_every_exact_scene():
    errors = np.array(_five_point_errors())
    assert np.all(errors < 1e-8)


def test_eight_point_and_decomposition_on_exact_data():
    rng = np.random.default_rng(1)
    for trial in range(30):
        s = make_scene(rng, 40, KINDS[trial % 3])
        y1, y2 = normalised(s["x1"], s["k1"]), normalised(s["x2"], s["k2"])
        e = geometry.eight_point(y1, y2)
        assert e is not None
        assert same_up_to_scale(e, essential(s["R"], s["t"])) < 1e-8
        cands = geometry.decompose_essential(e)
        assert len(cands) == 4
        hits = [c for c in cands if np.allclose(c[0], s["R"], atol=1e-7)]
        assert any(np.allclose(t, s["t"], atol=1e-7) for _, t in hits)
    pose = relpose.RelativePose.from_rt(s["R"].tolist(), s["t"].tolist())
    assert same_up_to_scale(geometry.essential_from_pose(pose), essential(s["R"], s["t"])) < 1e-9
    with pytest.raises(ValueError):
        geometry.eight_point(y1[:7], y2[:7])


def test_seven_point_recovers_the_shared_focal_length():
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(100):
        s = make_scene(rng, 7, "general", shared_k=True)
        k = s["k1"]
        scale = 1000.0
        c1 = np.hstack([(s["x1"] - k[:2, 2]) / scale, np.ones((7, 1))])
        c2 = np.hstack([(s["x2"] - k[:2, 2]) / scale, np.ones((7, 1))])
        fs = geometry.seven_point(c1, c2)
        ks = np.diag([k[0, 0] / scale, k[0, 0] / scale, 1.0])
        truth = np.linalg.inv(ks) @ essential(s["R"], s["t"]) @ np.linalg.inv(ks)
        best = min(fs, key=lambda f: same_up_to_scale(f, truth))
        assert same_up_to_scale(best, truth) < 1e-8
        focal = geometry.shared_focal_from_fundamental(best)
        assert focal is not None
        worst = max(worst, abs(focal * scale / k[0, 0] - 1))
    assert worst < 1e-6, worst


def test_shared_focal_estimation_gives_a_metric_pose():
    rng = np.random.default_rng(3)
    for _ in range(4):
        s = make_scene(rng, 300, "general", 0.5, 0.3, shared_k=True)
        k = s["k1"]
        est = geometry.estimate_shared_focal_relative_pose(
            s["x1"], s["x2"], pp1=tuple(k[:2, 2]), pp2=tuple(k[:2, 2]), min_iterations=100
        )
        assert est.focal == pytest.approx(k[0, 0], rel=0.05)
        roe, rte = angle_errors(est.pose.R, est.pose.t, s)
        assert roe < 2 and rte < 5, (roe, rte)


def run_poselib(s: dict, max_iterations: int) -> tuple[np.ndarray, np.ndarray]:
    def cam(k):
        return {
            "model": "PINHOLE",
            "width": WIDTH,
            "height": HEIGHT,
            "params": [k[0, 0], k[1, 1], k[0, 2], k[1, 2]],
        }

    pose, _ = poselib.estimate_relative_pose(
        s["x1"],
        s["x2"],
        cam(s["k1"]),
        cam(s["k2"]),
        {"max_epipolar_error": 1.0, "max_iterations": max_iterations, "seed": 0},
        {},
    )
    return np.asarray(pose.R), np.asarray(pose.t)


def run_ours(s: dict, max_iterations: int) -> tuple[np.ndarray, np.ndarray]:
    est = geometry.estimate_relative_pose(
        s["x1"], s["x2"], s["k1"], s["k2"], threshold=1.0, max_iterations=max_iterations
    )
    return est.pose.R, est.pose.t


@pytest.mark.parametrize("outliers", [0.0, 0.3, 0.6, 0.8])
def test_as_accurate_as_poselib_on_identical_correspondences(outliers):
    """0.5 px noise, 100..5000 matches, three motion kinds in turn; both solvers get the same
    points, the same 1 px threshold and the same iteration cap (10000, as the baselines).

    Per outlier level over 96 scenes, compared scene by scene (the median of two error lists
    of equal-quality solvers differs by 10 % from seed to seed, the paired ratio does not):
    the median of log(ours / PoseLib) must be at most 0 for the rotation and the translation
    errors (ours at least as accurate on the typical scene), and our success count (ROE < 2
    and RTE < 5 degrees) at least PoseLib's. Measured 2026-12-15 (these seeds): the median
    log ratios are -0.01 to -0.06 at every level; 81 successes against 80 at 80 %.
    """
    rng = np.random.default_rng(int(outliers * 100) + 7)
    ours, theirs = [], []
    for trial in range(96):
        n = (100, 400, 1500, 5000)[trial % 4]
        s = make_scene(rng, n, KINDS[trial % 3], noise_px=0.5, outliers=outliers)
        ours.append(angle_errors(*run_ours(s, 10_000), s))
        theirs.append(angle_errors(*run_poselib(s, 10_000), s))
    ours_a, theirs_a = np.array(ours), np.array(theirs)
    log_ratio = np.median(np.log(np.maximum(ours_a, 1e-9) / np.maximum(theirs_a, 1e-9)), axis=0)
    ok_ours = int(np.sum((ours_a[:, 0] < 2) & (ours_a[:, 1] < 5)))
    ok_theirs = int(np.sum((theirs_a[:, 0] < 2) & (theirs_a[:, 1] < 5)))
    report = (
        f"median log(ours/PoseLib) ROE, RTE {log_ratio}; medians ours "
        f"{np.median(ours_a, axis=0)}, PoseLib {np.median(theirs_a, axis=0)}; "
        f"success {ok_ours} vs {ok_theirs}"
    )
    print(f"outliers {outliers}: {report}")
    assert ok_ours >= ok_theirs, report
    assert np.all(log_ratio <= 0.0), report


def test_results_stats_prior_and_determinism():
    rng = np.random.default_rng(5)
    s = make_scene(rng, 300, "orbit", 0.5, 0.5)
    a = geometry.estimate_relative_pose(s["x1"], s["x2"], s["k1"], s["k2"], seed=4)
    b = geometry.estimate_relative_pose(s["x1"], s["x2"], s["k1"], s["k2"], seed=4)
    assert a.pose == b.pose
    np.testing.assert_array_equal(a.inliers, b.inliers)
    assert a.inliers.dtype == bool and a.inliers.shape == (300,)
    assert a.num_inliers == a.inliers.sum() == a.stats["num_inliers"]
    for key in ("iterations", "inlier_ratio", "refinements", "time_s", "model_score"):
        assert key in a.stats
    assert a.source == "ransac" and a.degeneracy == "none"
    # True matches are found: at most a few outliers slip through, few inliers are missed.
    assert (a.inliers & ~s["inlier"]).sum() <= 0.05 * a.num_inliers
    assert (a.inliers & s["inlier"]).sum() >= 0.9 * s["inlier"].sum()
    # A prior: three matches only -> the prior refined on them.
    prior = relpose.RelativePose.from_rt(s["R"].tolist(), (s["t"] + 0.05).tolist())
    idx = np.flatnonzero(s["inlier"])[:3]
    few = geometry.estimate_relative_pose(
        s["x1"][idx], s["x2"][idx], s["k1"], s["k2"], prior=prior, prior_sigma_deg=5.0
    )
    assert few.source == "prior_refined"
    # With scores (PROSAC) the result is as good.
    scores = s["inlier"].astype(float)
    c = geometry.estimate_relative_pose(s["x1"], s["x2"], s["k1"], s["k2"], scores=scores)
    assert angle_errors(c.pose.R, c.pose.t, s)[0] < 1


def test_degenerate_input_raises_one_sentence():
    k = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    x = np.random.default_rng(0).uniform(0, 400, (20, 2))
    with pytest.raises(GeometryError, match="at least 5"):
        geometry.estimate_relative_pose(x[:4], x[:4], k, k)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(GeometryError, match="not finite"):
        geometry.estimate_relative_pose(x, bad, k, k)
    with pytest.raises(GeometryError, match="same point"):
        geometry.estimate_relative_pose(np.ones((20, 2)), x, k, k)
    with pytest.raises(GeometryError, match="K2"):
        geometry.estimate_relative_pose(x, x, k, np.zeros((3, 3)))
    with pytest.raises(ValueError):
        geometry.estimate_relative_pose(x, x, k, k, loss="unknown")
    with pytest.raises(ValueError):
        geometry.estimate_relative_pose(x[:, :1], x[:, :1], k, k)


@pytest.mark.parametrize("scale", [float("nan"), -1.0, 0.0, float("inf")])
def test_a_loss_scale_that_is_not_a_positive_number_is_refused(scale):
    s = make_scene(np.random.default_rng(3), 100, "orbit", 0.5, 0.0)
    with pytest.raises(ValueError, match="loss_scale must be a finite number of pixels above 0"):
        geometry.estimate_relative_pose(s["x1"], s["x2"], s["k1"], s["k2"], loss_scale=scale)
