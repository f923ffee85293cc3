"""Named feature-based methods: detector + matcher + robust solver."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from relpose.baselines.estimate import Estimate, pose_to_estimate
from relpose.baselines.features import Features, OpenCvDetector, XFeatDetector
from relpose.baselines.solvers import solve_opencv, solve_poselib, solve_relpose

__all__ = ["DETECTORS", "METHODS", "SOLVERS", "PairEstimator", "estimator"]


DETECTORS: dict[str, Callable[[], Any]] = {
    "orb": lambda: OpenCvDetector("orb", max_features=5000),
    "sift": lambda: OpenCvDetector("sift", max_features=4000),
    "xfeat": lambda: XFeatDetector("mnn"),
    "xfeat-lg": lambda: XFeatDetector("lighterglue"),
}
"""Feature detector + matcher factories by name."""

SOLVERS = ("5pt", "magsac", "poselib", "relpose")
"""Robust relative-pose solvers by name."""

METHODS = tuple(f"{d}+{s}" for d in DETECTORS for s in SOLVERS)
"""Every method name :func:`estimator` accepts."""


class PairEstimator:
    """A feature-based relative-pose method: detector + matcher + robust solver.

    :meth:`estimate` runs it on two images; :meth:`detect` and :meth:`estimate_features` let a
    caller reuse one image's features across pairs. ``time_ms`` of an estimate always counts
    both images' feature extraction, matching and solving, as a single pair would cost.
    """

    def __init__(self, name: str, threshold_px: float = 1.0, seed: int = 0) -> None:
        detector, _, solver = name.partition("+")
        if detector not in DETECTORS or solver not in SOLVERS:
            raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
        self.name = name
        self.solver = solver
        self.threshold_px = threshold_px
        self.seed = seed
        self.detector = DETECTORS[detector]()

    def detect(self, image: np.ndarray) -> Features:
        """Features of one image (cacheable per image)."""
        return self.detector.detect(image)

    def estimate_features(
        self, fa: Features, fb: Features, k_a: np.ndarray, k_b: np.ndarray
    ) -> Estimate:
        """The pose from two images' features."""
        matched = self.detector.match(fa, fb)
        start = time.perf_counter()
        k_a = np.asarray(k_a, dtype=np.float64).reshape(3, 3)
        k_b = np.asarray(k_b, dtype=np.float64).reshape(3, 3)
        if self.solver == "poselib":
            found = solve_poselib(
                matched.points_a,
                matched.points_b,
                k_a,
                k_b,
                fa.image_size,
                fb.image_size,
                self.threshold_px,
                self.seed,
            )
        elif self.solver == "relpose":
            found = solve_relpose(
                matched.points_a, matched.points_b, k_a, k_b, self.threshold_px, self.seed
            )
        else:
            method = cv2.RANSAC if self.solver == "5pt" else cv2.USAC_MAGSAC
            found = solve_opencv(
                matched.points_a,
                matched.points_b,
                k_a,
                k_b,
                method,
                self.threshold_px,
                seed=self.seed,
            )
        elapsed = fa.time_ms + fb.time_ms + matched.time_ms + (time.perf_counter() - start) * 1e3
        if found is None:
            return Estimate.failure(elapsed, inliers=0)
        r, t, inliers = found
        return pose_to_estimate(r, t, inliers, elapsed)

    def estimate(
        self, image_a: np.ndarray, image_b: np.ndarray, k_a: np.ndarray, k_b: np.ndarray
    ) -> Estimate:
        """The relative pose a -> b of two images with intrinsics ``k_a``, ``k_b`` (3x3)."""
        return self.estimate_features(self.detect(image_a), self.detect(image_b), k_a, k_b)


def estimator(name: str, threshold_px: float = 1.0, seed: int = 0) -> PairEstimator:
    """The method called ``name`` (one of :data:`METHODS`)."""
    return PairEstimator(name, threshold_px=threshold_px, seed=seed)
