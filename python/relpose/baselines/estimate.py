"""The answer of one method for one pair, in the project convention."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import poselib

__all__ = ["Estimate", "pose_to_estimate", "quaternion_from_matrix"]


@dataclass(frozen=True)
class Estimate:
    """One method's answer for one pair.

    ``q`` is (w, x, y, z) with ``w >= 0`` and ``t`` a unit vector, both for ``x_b = R x_a + t``,
    both ``None`` when ``failed``. ``inliers`` is the number of correspondences supporting the
    pose (``None`` for methods without correspondences); ``time_ms`` the wall time the method
    spent on the pair.
    """

    q: np.ndarray | None
    t: np.ndarray | None
    inliers: int | None
    failed: bool
    time_ms: float

    @classmethod
    def failure(cls, time_ms: float, inliers: int | None = None) -> Estimate:
        """A failed estimate (no pose found)."""
        return cls(q=None, t=None, inliers=inliers, failed=True, time_ms=time_ms)


def quaternion_from_matrix(r: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z), ``w >= 0``, of a rotation matrix (via PoseLib)."""
    pose = poselib.CameraPose()
    pose.R = np.asarray(r, dtype=np.float64).reshape(3, 3)
    q = np.asarray(pose.q, dtype=np.float64)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def pose_to_estimate(r: np.ndarray, t: np.ndarray, inliers: int | None, time_ms: float) -> Estimate:
    """An estimate from a rotation matrix and a translation (normalised here).

    Fails (rather than raising) when the translation is zero or anything is non-finite.
    """
    r = np.asarray(r, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(t))
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t)) and norm > 0.0):
        return Estimate.failure(time_ms, inliers)
    return Estimate(q=quaternion_from_matrix(r), t=t / norm, inliers=inliers, failed=False, time_ms=time_ms)
