"""The paper's pose loss and batch error angles for validation."""

from __future__ import annotations

import numpy as np
import torch

from relpose import metrics


def pose_loss(
    q_hat: torch.Tensor, t_hat: torch.Tensor, q: torch.Tensor, t: torch.Tensor, beta: float = 10.0
) -> torch.Tensor:
    """``||t_hat - t|| + beta ||q_hat - q||`` (Euclidean norms), averaged over the batch.

    ``q`` has w >= 0 and ``|t| = 1``; the predictions are the network's (normalised) outputs.
    """
    return (
        torch.linalg.vector_norm(t_hat - t, dim=1)
        + beta * torch.linalg.vector_norm(q_hat - q, dim=1)
    ).mean()


def pose_errors_deg(
    q_est: np.ndarray, t_est: np.ndarray, q_gt: np.ndarray, t_gt: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair ROE and RTE in degrees, computed by the core's metrics."""
    roe = metrics.rotation_errors_deg(
        np.asarray(q_est, dtype=np.float64), np.asarray(q_gt, dtype=np.float64)
    )
    rte = metrics.translation_angle_errors_deg(
        np.asarray(t_est, dtype=np.float64), np.asarray(t_gt, dtype=np.float64)
    )
    return np.asarray(roe), np.asarray(rte)
