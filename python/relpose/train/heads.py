"""The heads: two embeddings -> raw ``q`` and ``t`` (``linear``, ``mlp``, ``corr``, ``flow``)."""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


class LinearHead(nn.Module):
    """The paper's regression part: FC1 (4) and FC2 (3) on the concatenated features."""

    def __init__(self, features: int) -> None:
        super().__init__()
        self.fc_q = nn.Linear(2 * features, 4)
        self.fc_t = nn.Linear(2 * features, 3)
        with torch.no_grad():
            for fc in (self.fc_q, self.fc_t):
                fc.weight.mul_(0.1)
            self.fc_q.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([a.flatten(1), b.flatten(1)], dim=1)
        return self.fc_q(x), self.fc_t(x)


class MlpHead(nn.Module):
    """An MLP over the concatenation of both (reduced) embeddings: the images interact."""

    def __init__(self, features: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(2 * features, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, 7)
        _init_pose_output(self.out)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([a.flatten(1), b.flatten(1)], dim=1)
        x = F.relu(self.fc2(F.relu(self.fc1(x))))
        y = self.out(x)
        return y[:, :4], y[:, 4:]


class CorrelationHead(nn.Module):
    """Correlation layer between the two maps, then convolutions and an MLP.

    ``corr[n, i, y, x] = <a[n, :, pos_i], b[n, :, y, x]>`` for every position ``i`` of map a:
    a ``[N, h*w, h, w]`` volume over map b's grid, which says where each part of image a went.
    """

    def __init__(self, channels: int, h: int, w: int, hidden: int) -> None:
        super().__init__()
        hw = h * w
        self.conv1 = nn.Conv2d(hw, 128, 3, padding=1)
        self.conv2 = nn.Conv2d(128, 128, 3, stride=2, padding=1)
        h2, w2 = (h + 1) // 2, (w + 1) // 2
        self.fc1 = nn.Linear(128 * h2 * w2, hidden)
        self.out = nn.Linear(hidden, 7)
        _init_pose_output(self.out)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n, _, h, w = a.shape
        corr = torch.bmm(a.flatten(2).transpose(1, 2), b.flatten(2))  # [N, hw_a, hw_b]
        corr = corr.reshape(n, h * w, h, w)
        x = F.relu(self.conv1(corr))
        x = F.relu(self.conv2(x))
        x = F.relu(self.fc1(x.flatten(1)))
        y = self.out(x)
        return y[:, :4], y[:, 4:]


#: The grid the flow head's network works on: the flow fields of a larger map are averaged
#: down to it (a 227x227 input gives exactly this grid, so there it is the identity).
FLOW_GRID = (14, 14)


def _grid_positions(h: Any, w: Any, like: torch.Tensor) -> torch.Tensor:
    """``[h*w, 2]`` (x, y) positions of an h x w grid, row-major, spanning [-1, 1] per axis
    (``linspace``); written with ``arange`` so a traced graph keeps it for any size."""

    def axis(n: Any) -> torch.Tensor:
        i = torch.arange(n, dtype=like.dtype, device=like.device)
        return i * (2.0 / torch.clamp(torch.as_tensor(n, dtype=like.dtype) - 1.0, min=1.0)) - 1.0

    ys, xs = torch.meshgrid(axis(h), axis(w), indexing="ij")
    return torch.stack([xs.flatten(), ys.flatten()], 1)


def _mean_bins(x: torch.Tensor, n: int, dim: int) -> torch.Tensor:
    """Adaptive average pooling of axis ``dim`` to ``n`` bins (bin i averages
    ``floor(i a / n) .. ceil((i + 1) a / n)``, a = the axis length), as slices whose bounds
    come from the runtime shape (``adaptive_avg_pool2d`` is not exportable at dynamic sizes)."""
    a = x.shape[dim]
    parts = []
    for i in range(n):
        start = (a * i) // n
        end = (a * (i + 1) + n - 1) // n
        parts.append(x.narrow(dim, start, end - start).mean(dim=dim, keepdim=True))
    return torch.cat(parts, dim=dim)


class FlowHead(nn.Module):
    """Soft correspondences between the two maps, then a small network on the flow field.

    From the similarity ``s[i, j] = <a_i, b_j>`` of every position i of map a and j of map b,
    a softmax over j (a learnt temperature) gives for each i the expected position in b, its
    spread (standard deviation per axis) and ``max_j s[i, j]``; the same from b to a. With
    the positions in [-1, 1] that is 7 channels per direction on each map's grid (position,
    displacement, spread, best similarity), 14 in all, averaged to :data:`FLOW_GRID` (any map
    size works: the maps of two images may differ) for convolutions and an MLP.
    """

    def __init__(self, hidden: int) -> None:
        super().__init__()
        h, w = FLOW_GRID
        self.log_temperature = nn.Parameter(torch.tensor(math.log(20.0)))
        self.conv1 = nn.Conv2d(14, 64, 3, padding=1)
        self.conv2 = nn.Conv2d(64, 128, 3, stride=2, padding=1)
        self.conv3 = nn.Conv2d(128, 128, 3, stride=2, padding=1)
        h4, w4 = (((h + 1) // 2) + 1) // 2, (((w + 1) // 2) + 1) // 2
        self.fc1 = nn.Linear(128 * h4 * w4, hidden)
        self.out = nn.Linear(hidden, 7)
        _init_pose_output(self.out)

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
        # checkpoints before the head took any map size stored the 14x14 grid as a buffer
        state_dict.pop(prefix + "grid", None)
        super()._load_from_state_dict(state_dict, prefix, *args)

    def _field(self, sim: torch.Tensor, src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
        """``sim`` [N, source positions, target positions] of the source map ``src`` and the
        target map ``dst`` -> the flow field [N, 7, h, w] on the source map's grid."""
        n = sim.shape[0]
        h, w = src.shape[-2], src.shape[-1]
        target = _grid_positions(dst.shape[-2], dst.shape[-1], sim)
        p = torch.softmax(sim * self.log_temperature.exp(), dim=2)
        mean = p @ target
        spread = torch.sqrt(torch.clamp(p @ (target * target) - mean * mean, min=1e-6))
        best = sim.max(dim=2, keepdim=True).values
        grid = _grid_positions(h, w, sim).unsqueeze(0).expand(n, -1, -1)
        feats = torch.cat([grid, mean - grid, spread, best], dim=2)
        return feats.transpose(1, 2).reshape(n, 7, h, w)

    @staticmethod
    def _to_grid(field: torch.Tensor) -> torch.Tensor:
        if not torch.jit.is_tracing() and tuple(field.shape[-2:]) == FLOW_GRID:
            return field
        return _mean_bins(_mean_bins(field, FLOW_GRID[0], 2), FLOW_GRID[1], 3)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sim = torch.bmm(a.flatten(2).transpose(1, 2), b.flatten(2))  # [N, hw_a, hw_b]
        ab = self._to_grid(self._field(sim, a, b))
        ba = self._to_grid(self._field(sim.transpose(1, 2), b, a))
        x = torch.cat([ab, ba], dim=1)
        x = F.relu(self.conv1(x))
        x = F.relu(self.conv2(x))
        x = F.relu(self.conv3(x))
        x = F.relu(self.fc1(x.flatten(1)))
        y = self.out(x)
        return y[:, :4], y[:, 4:]


def _init_pose_output(fc: nn.Linear) -> None:
    """Small output weights and an identity-quaternion bias, so training starts near identity."""
    with torch.no_grad():
        fc.weight.mul_(0.1)
        fc.bias.zero_()
        fc.bias[0] = 1.0
