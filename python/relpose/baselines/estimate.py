"""The answer of one method for one pair, in the project convention."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from relpose import RelativePose
from relpose.errors import GeometryError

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
    """The unit quaternion (w, x, y, z), ``w >= 0``, of a rotation matrix (the core's conversion)."""
    return np.asarray(
        RelativePose.from_rt(
            np.asarray(r, dtype=np.float64).reshape(3, 3).tolist(), [0.0, 0.0, 1.0]
        ).q
    )


def pose_to_estimate(r: np.ndarray, t: np.ndarray, inliers: int | None, time_ms: float) -> Estimate:
    """An estimate from a rotation matrix and a translation (the core checks R and normalises t).

    Fails (rather than raising) when R is not a rotation, t is zero or anything is non-finite.
    """
    try:
        pose = RelativePose.from_rt(
            np.asarray(r, dtype=np.float64).reshape(3, 3).tolist(),
            [float(v) for v in np.asarray(t).reshape(3)],
        )
    except GeometryError:
        return Estimate.failure(time_ms, inliers)
    return Estimate(
        q=np.asarray(pose.q), t=np.asarray(pose.t), inliers=inliers, failed=False, time_ms=time_ms
    )
