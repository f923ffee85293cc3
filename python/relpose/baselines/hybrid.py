"""The hybrid estimator: the classical pose where its inlier support is strong, the CNN's otherwise.

A :class:`HybridRule` keeps the classical (feature-based) estimate when it did not fail, has
at least ``min_inliers`` inliers and, if ``max_disagreement_deg`` is set, its rotation is
within that angle of the CNN's (a geometrically implausible RANSAC solution is rejected);
otherwise it takes the CNN estimate. :func:`fit_rule` picks the rule on a validation split,
never on the test split.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from relpose import metrics
from relpose.baselines.estimate import Estimate

__all__ = [
    "DISAGREEMENT_GRID",
    "INLIER_GRID",
    "MIN_CHECK_GAIN",
    "FitResult",
    "HybridRule",
    "combine",
    "fit_rule",
]

INLIER_GRID = (0, 10, 15, 20, 30, 40, 50, 75, 100, 150, 200, 300, 500, 1_000_000)
"""Inlier thresholds :func:`fit_rule` tries (the last one means "always the CNN")."""

DISAGREEMENT_GRID: tuple[float | None, ...] = (None, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0, 90.0)
"""Rotation-disagreement limits :func:`fit_rule` tries (``None``: no check)."""


@dataclass(frozen=True)
class HybridRule:
    """Use the classical estimate iff it succeeded with ``>= min_inliers`` inliers and (if set)
    its rotation is within ``max_disagreement_deg`` of the CNN's."""

    min_inliers: int
    max_disagreement_deg: float | None = None

    def use_classical(self, classical: Estimate, cnn: Estimate) -> bool:
        """Whether the rule keeps the classical estimate for this pair."""
        if classical.failed or classical.q is None or (classical.inliers or 0) < self.min_inliers:
            return False
        if self.max_disagreement_deg is None or cnn.failed or cnn.q is None:
            return True
        return (
            float(metrics.rotation_error_deg(list(classical.q), list(cnn.q)))
            <= self.max_disagreement_deg
        )

    def __str__(self) -> str:
        check = (
            ""
            if self.max_disagreement_deg is None
            else f", rotation within {self.max_disagreement_deg:g} deg of the CNN"
        )
        return f"classical if inliers >= {self.min_inliers}{check}, else CNN"


def combine(rule: HybridRule, classical: Estimate, cnn: Estimate) -> Estimate:
    """The hybrid estimate; its time is both parts' (both always run)."""
    chosen = classical if rule.use_classical(classical, cnn) else cnn
    return Estimate(
        q=chosen.q,
        t=chosen.t,
        inliers=classical.inliers,
        failed=chosen.failed,
        time_ms=classical.time_ms + cnn.time_ms,
    )


@dataclass(frozen=True)
class FitResult:
    """The rule :func:`fit_rule` chose and the validation score of every rule it tried."""

    rule: HybridRule
    share_under_10: float
    median_roe_deg: float
    table: list[dict[str, Any]]


def _median(v: Sequence[float]) -> float:
    return float(np.median(np.asarray(v, dtype=np.float64)))


MIN_CHECK_GAIN = 0.02
"""The rotation-agreement check must raise the validation share under 10 degrees by this much
over the best rule without it to be chosen (a guard against fitting the check to noise)."""


def fit_rule(
    classical: Sequence[Estimate],
    cnn: Sequence[Estimate],
    classical_roe: Sequence[float],
    cnn_roe: Sequence[float],
    inlier_grid: Sequence[int] = INLIER_GRID,
    disagreement_grid: Sequence[float | None] = DISAGREEMENT_GRID,
    min_check_gain: float = MIN_CHECK_GAIN,
) -> FitResult:
    """The rule with the largest share of validation ROE <= 10 degrees (ties: lower median ROE,
    then lower mean ROE, then the looser check), from estimates and their ROE (failures as 180)
    on validation pairs. A rule with the rotation-agreement check wins only if it beats the best
    rule without one by ``min_check_gain`` in that share."""
    n = len(classical)
    if n == 0 or not (len(cnn) == len(classical_roe) == len(cnn_roe) == n):
        raise ValueError(
            f"fit_rule needs equally many non-zero validation estimates, got {n}, {len(cnn)}, {len(classical_roe)}, {len(cnn_roe)}"
        )
    table = []
    Best = tuple[tuple[float, float, float, int], HybridRule, float, float]
    best: dict[bool, Best] = {}
    for k, limit in enumerate(disagreement_grid):
        for min_inliers in inlier_grid:
            rule = HybridRule(min_inliers, limit)
            roe = [
                classical_roe[i] if rule.use_classical(classical[i], cnn[i]) else cnn_roe[i]
                for i in range(n)
            ]
            share = sum(1 for e in roe if e <= 10.0) / n
            median = _median(roe)
            mean = float(np.mean(roe))
            table.append(
                {
                    "min_inliers": min_inliers,
                    "max_disagreement_deg": limit,
                    "share_under_10": share,
                    "median_roe_deg": median,
                    "mean_roe_deg": mean,
                }
            )
            score = (share, -median, -mean, -k)
            checked = limit is not None
            if checked not in best or score > best[checked][0]:
                best[checked] = (score, rule, share, median)
    if not best:
        raise ValueError("fit_rule needs non-empty grids")
    chosen = best.get(False)
    if chosen is None or (True in best and best[True][2] >= chosen[2] + min_check_gain):
        chosen = best[True]
    return FitResult(
        rule=chosen[1], share_under_10=chosen[2], median_roe_deg=chosen[3], table=table
    )
