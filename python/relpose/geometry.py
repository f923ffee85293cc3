"""Two-view geometry computed by the Rust core: robust relative pose and minimal solvers.

Convention: ``x_2 = R x_1 + t``, ``E = [t]_x R``, ``x_2^T E x_1 = 0`` for normalised image
points; the returned translation has ``|t| = 1``.

:func:`estimate_relative_pose` is LO-RANSAC in the manner of PoseLib's: five-point samples,
MSAC on the truncated Sampson error in pixels, local optimisation, adaptive stopping, PROSAC
ordering when ``scores`` are given, and a final Levenberg-Marquardt refinement with a robust
loss. A ``prior`` (a :class:`relpose.RelativePose` with ``prior_sigma_deg``) filters matches,
penalises hypotheses far from it and is refined when too few matches remain.

>>> import numpy as np
>>> from relpose import geometry
>>> est = geometry.estimate_relative_pose(x1, x2, K1, K2, threshold=1.0)  # doctest: +SKIP
>>> est.pose.R, est.pose.t, est.inliers.sum(), est.stats["iterations"]  # doctest: +SKIP
"""

from relpose._relpose import (
    TwoViewEstimate,
    decompose_essential,
    eight_point,
    essential_from_pose,
    estimate_relative_pose,
    estimate_shared_focal_relative_pose,
    five_point,
    seven_point,
    shared_focal_from_fundamental,
)

__all__ = [
    "TwoViewEstimate",
    "decompose_essential",
    "eight_point",
    "essential_from_pose",
    "estimate_relative_pose",
    "estimate_shared_focal_relative_pose",
    "five_point",
    "seven_point",
    "shared_focal_from_fundamental",
]
