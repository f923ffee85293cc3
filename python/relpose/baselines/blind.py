"""The image-blind baseline: identity rotation and the mean training translation direction.

It never looks at the images, so it measures how much a rig's pose prior alone is worth
(on DTU's rig it already scores a median ROE near 29 degrees).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from relpose.baselines.estimate import Estimate
from relpose.baselines.records import Pair

__all__ = ["IDENTITY_Q", "image_blind", "mean_direction"]

IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])
"""The identity rotation (w, x, y, z)."""


def mean_direction(pairs: Sequence[Pair]) -> np.ndarray:
    """The normalised mean of the pairs' ground-truth translation directions."""
    ts = [np.asarray(p["t"], dtype=np.float64) for p in pairs if p.get("t") is not None]
    if not ts:
        raise ValueError("the image-blind prior needs pairs with ground-truth translations")
    mean = np.mean(ts, axis=0)
    norm = float(np.linalg.norm(mean))
    if norm < 1e-9:
        raise ValueError("the training translation directions average to zero; no mean direction")
    return mean / norm


def image_blind(train_pairs: Sequence[Pair]) -> Estimate:
    """The image-blind estimate for any pair, given the training pairs."""
    return Estimate(
        q=IDENTITY_Q.copy(), t=mean_direction(train_pairs), inliers=None, failed=False, time_ms=0.0
    )
