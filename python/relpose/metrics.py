"""Pose-error metrics, computed by the Rust core.

ROE is the rotation angle between estimate and truth, ``2 acos |<q_est, q_gt>|``; RTE the
angle between translation directions, ``acos <t_est, t_gt>``; both in degrees. A failed
estimate counts as :data:`FAILURE_ERROR_DEG` (180) in every summary.
"""

from relpose._relpose import (
    FAILURE_ERROR_DEG,
    cumulative_curve,
    rotation_error_deg,
    rotation_errors_deg,
    summary,
    translation_angle_error_deg,
    translation_angle_errors_deg,
)

__all__ = [
    "FAILURE_ERROR_DEG",
    "cumulative_curve",
    "rotation_error_deg",
    "rotation_errors_deg",
    "summary",
    "translation_angle_error_deg",
    "translation_angle_errors_deg",
]
