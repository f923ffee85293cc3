"""Spatial pyramid pooling (the paper's ``cnnAspp`` / ``cnnBspp``): n x n max-pooling bins
per level, and the error of an input too small for them."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn


class InputTooSmallError(ValueError):
    """The input image is too small for the network (a feature map smaller than a level)."""


def spp_bin(a: int, n: int) -> tuple[int, int]:
    """Window ``ceil(a/n)`` and stride ``floor(a/n)`` of an n-bin level over a map of size a."""
    if a < n:
        raise InputTooSmallError(f"feature map side {a} is smaller than the SPP level {n}")
    return math.ceil(a / n), a // n


class SpatialPyramidPool(nn.Module):
    """Max-pooling pyramid as in the paper: n x n bins with window ceil(a/n), stride floor(a/n).

    Height and width are handled separately (non-square maps). The pooling is written as
    slices and reductions whose bounds come from the runtime shape, so an exported ONNX graph
    stays correct at every input size (a ``MaxPool`` with kernel sizes from the example input
    would be frozen at export).
    """

    def __init__(self, levels: Sequence[int]) -> None:
        super().__init__()
        self.levels = tuple(int(n) for n in levels)

    def output_features(self, channels: int) -> int:
        """Length of the output vector for a map of ``channels`` channels."""
        return channels * sum(n * n for n in self.levels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2], x.shape[-1]
        if not torch.jit.is_tracing() and not torch.onnx.is_in_onnx_export():
            finest = max(self.levels)
            if int(h) < finest or int(w) < finest:
                raise InputTooSmallError(
                    f"the {int(h)}x{int(w)} feature map is smaller than the finest SPP level "
                    f"{finest}x{finest}; use a larger input image"
                )
        out = []
        for n in self.levels:
            rows = self._pool_axis(x, n, h, dim=2)
            cells = self._pool_axis(rows, n, w, dim=3)
            out.append(cells.flatten(1))
        return torch.cat(out, dim=1)

    @staticmethod
    def _pool_axis(x: torch.Tensor, n: int, a: Any, dim: int) -> torch.Tensor:
        window = (a + n - 1) // n
        stride = a // n
        parts = []
        for i in range(n):
            start = stride * i
            parts.append(x.narrow(dim, start, window).amax(dim=dim, keepdim=True))
        return torch.cat(parts, dim=dim) if n > 1 else parts[0]
