"""Robust relative-pose solvers on putative correspondences (pixels, x then y)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import poselib

from relpose import geometry
from relpose.errors import GeometryError

__all__ = ["solve_opencv", "solve_poselib", "solve_relpose", "unique_correspondences"]


def unique_correspondences(
    points_a: np.ndarray, points_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The correspondences whose point in a and point in b are each used once (first kept).

    SIFT returns one keypoint per dominant orientation, so one location can match two
    points of the other image; a RANSAC sample holding two such matches is degenerate and
    OpenCV's five-point solver then raises (``solvePoly``) instead of skipping the sample.
    """
    _, first_a = np.unique(points_a, axis=0, return_index=True)
    _, first_b = np.unique(points_b, axis=0, return_index=True)
    keep = np.intersect1d(first_a, first_b)  # sorted: first-seen order
    return points_a[keep], points_b[keep]


def _normalised(points: np.ndarray, k: np.ndarray) -> np.ndarray:
    homogeneous = np.hstack([points, np.ones((points.shape[0], 1))])
    return np.linalg.solve(k, homogeneous.T).T[:, :2]


def solve_opencv(
    points_a: np.ndarray,
    points_b: np.ndarray,
    k_a: np.ndarray,
    k_b: np.ndarray,
    method: int = cv2.RANSAC,
    threshold_px: float = 1.0,
    confidence: float = 0.999,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """Five-point essential matrix (``cv2.findEssentialMat``) + ``cv2.recoverPose``.

    Points are normalised with each view's own K, so the two views may differ; the pixel
    threshold is converted with the mean focal length. Returns ``(R, t, inliers)`` or ``None``.
    """
    points_a, points_b = unique_correspondences(points_a, points_b)
    if points_a.shape[0] < 5:
        return None
    na = _normalised(points_a, k_a)
    nb = _normalised(points_b, k_b)
    focal = float(np.mean([k_a[0, 0], k_a[1, 1], k_b[0, 0], k_b[1, 1]]))
    cv2.setRNGSeed(seed)
    try:
        e, mask = cv2.findEssentialMat(
            na, nb, np.eye(3), method=method, prob=confidence, threshold=threshold_px / focal
        )
        if e is None or mask is None or e.shape[0] < 3:
            return None
        best: tuple[np.ndarray, np.ndarray, int] | None = None
        for i in range(e.shape[0] // 3):  # the five-point solver may return several solutions
            count, r, t, _ = cv2.recoverPose(
                e[3 * i : 3 * i + 3], na, nb, np.eye(3), mask=mask.copy()
            )
            if count > 0 and (best is None or count > best[2]):
                best = (r, t.reshape(3), int(count))
    except cv2.error:
        # Degenerate correspondences (e.g. all on one point) make OpenCV's solvers assert.
        return None
    return best


def _poselib_camera(k: np.ndarray, size: tuple[int, int]) -> dict[str, Any]:
    return {
        "model": "PINHOLE",
        "width": size[0],
        "height": size[1],
        "params": [k[0, 0], k[1, 1], k[0, 2], k[1, 2]],
    }


def solve_poselib(
    points_a: np.ndarray,
    points_b: np.ndarray,
    k_a: np.ndarray,
    k_b: np.ndarray,
    size_a: tuple[int, int],
    size_b: tuple[int, int],
    max_epipolar_error_px: float = 1.0,
    seed: int = 0,
    max_iterations: int = 10_000,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """PoseLib LO-RANSAC five-point relative pose with bundle refinement, or ``None``.

    Duplicate correspondences are removed first (see :func:`unique_correspondences`).

    ``max_iterations`` caps RANSAC (PoseLib's default, 100000, takes seconds per pair when
    nearly all matches are outliers).
    """
    points_a, points_b = unique_correspondences(points_a, points_b)
    if points_a.shape[0] < 5:
        return None
    pose, info = poselib.estimate_relative_pose(
        points_a,
        points_b,
        _poselib_camera(k_a, size_a),
        _poselib_camera(k_b, size_b),
        {
            "max_epipolar_error": max_epipolar_error_px,
            "seed": seed,
            "max_iterations": max_iterations,
        },
        {},
    )
    inliers = int(info.get("num_inliers", 0))
    if inliers < 5:
        return None
    return np.asarray(pose.R), np.asarray(pose.t), inliers


def solve_relpose(
    points_a: np.ndarray,
    points_b: np.ndarray,
    k_a: np.ndarray,
    k_b: np.ndarray,
    max_epipolar_error_px: float = 1.0,
    seed: int = 0,
    max_iterations: int = 10_000,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The core's LO-RANSAC five-point relative pose with robust refinement
    (:func:`relpose.geometry.estimate_relative_pose`), or ``None``.

    Same input handling as :func:`solve_poselib` (duplicates removed, the same threshold and
    iteration cap), so the two compare on identical correspondences.
    """
    points_a, points_b = unique_correspondences(points_a, points_b)
    if points_a.shape[0] < 5:
        return None
    try:
        est = geometry.estimate_relative_pose(
            points_a,
            points_b,
            k_a,
            k_b,
            threshold=max_epipolar_error_px,
            seed=seed,
            max_iterations=max_iterations,
        )
    except GeometryError:
        return None  # degenerate matches (e.g. all on one point) or no supported model
    if est.num_inliers < 5:
        return None
    return np.asarray(est.pose.R), np.asarray(est.pose.t), int(est.num_inliers)
