"""Pins the relative-pose convention against OpenCV's five-point solver.

Points are projected with the real DTU cameras; cv2.findEssentialMat + cv2.recoverPose must
return the same R and (unit) t as the core's relative pose of those cameras.
"""

import cv2
import numpy as np
import pytest

from relpose import RelativePose, datasets, metrics


def project(view, x):
    cam = (view.R @ x.T).T + view.t
    uv = (view.K @ cam.T).T
    return uv[:, :2] / uv[:, 2:], cam[:, 2]


@pytest.mark.parametrize("a,b", [(0, 1), (0, 10), (5, 30), (20, 48)])
def test_opencv_five_point_agrees_with_relative_pose(data, a, b):
    rig = datasets.load_dtu_rig(data / "dtu_calibration" / "cal18", positions=49)
    va, vb = rig[a], rig[b]
    rng = np.random.default_rng(a * 100 + b)
    # Points in front of both cameras, around the object 425-935 mm away.
    focus = (va.center + vb.center) / 2 + 650 * (va.R[2] + vb.R[2]) / 2
    x = focus + rng.uniform(-150, 150, size=(200, 3))
    ua, za = project(va, x)
    ub, zb = project(vb, x)
    assert (za > 0).all() and (zb > 0).all()
    # Same intrinsics to ~0.002 px on DTU: normalise with each camera's own K.
    na = cv2.undistortPoints(ua.reshape(-1, 1, 2), va.K, None).reshape(-1, 2)
    nb = cv2.undistortPoints(ub.reshape(-1, 1, 2), vb.K, None).reshape(-1, 2)
    e, mask = cv2.findEssentialMat(na, nb, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=1e-4)
    _, r, t, _ = cv2.recoverPose(e[:3], na, nb, np.eye(3), mask=mask)
    est = RelativePose.from_rt(r.tolist(), t.ravel().tolist())
    gt = RelativePose.between(va.R.tolist(), va.t.tolist(), vb.R.tolist(), vb.t.tolist())
    assert metrics.rotation_error_deg(est.q, gt.q) < 0.01
    assert metrics.translation_angle_error_deg(est.t, gt.t) < 0.05
    # And the pair list carries the same ground truth.
    pair = next(p for p in rig.pairs(min_overlap=0.0) if (p["index_a"], p["index_b"]) == (a, b))
    np.testing.assert_allclose(pair["q"], gt.q, atol=1e-12)
    np.testing.assert_allclose(pair["t"], gt.t, atol=1e-12)
