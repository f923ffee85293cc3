"""The paper's AlexNet-style branch (``cnnA``, ``cnnB``, ``cnnAspp``, ``cnnBspp``), its channel
plans, and its initialisation from local AlexNet weights (``--init``)."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

#: Channel plans of the AlexNet-style branch: conv1..conv5 output channels and conv1 padding.
CHANNEL_PLANS: dict[str, tuple[tuple[int, int, int, int, int], int]] = {
    "paper": ((96, 256, 384, 384, 256), 0),
    "torchvision": ((64, 192, 384, 256, 256), 2),
}


class AlexBranch(nn.Module):
    """The paper's branch: five convolutions with ReLU, pool after conv1, conv2 (and conv5)."""

    def __init__(self, plan: str = "paper", pool5: bool = False) -> None:
        super().__init__()
        (c1, c2, c3, c4, c5), pad1 = CHANNEL_PLANS[plan]
        self.out_channels = c5
        self.conv1 = nn.Conv2d(3, c1, 11, stride=4, padding=pad1)
        self.pool1 = nn.MaxPool2d(3, 2)
        self.conv2 = nn.Conv2d(c1, c2, 5, stride=1, padding=2)
        self.pool2 = nn.MaxPool2d(3, 2)
        self.conv3 = nn.Conv2d(c2, c3, 3, stride=1, padding=1)
        self.conv4 = nn.Conv2d(c3, c4, 3, stride=1, padding=1)
        self.conv5 = nn.Conv2d(c4, c5, 3, stride=1, padding=1)
        self.pool5 = nn.MaxPool2d(3, 2) if pool5 else None

    def convs(self) -> list[nn.Conv2d]:
        """The five convolutions in order."""
        return [self.conv1, self.conv2, self.conv3, self.conv4, self.conv5]

    #: Number of stages :meth:`forward` can start or stop at (one per convolution).
    stages = 5

    def forward(self, x: torch.Tensor, start: int = 0, stop: int | None = None) -> torch.Tensor:
        """Stages ``start..stop`` (stage i = conv i+1 with its ReLU and pooling); all by default."""
        stop = self.stages if stop is None else stop
        for i in range(start, stop):
            x = F.relu(self.convs()[i](x))
            if i == 0:
                x = self.pool1(x)
            elif i == 1:
                x = self.pool2(x)
            elif i == 4 and self.pool5 is not None:
                x = self.pool5(x)
        return x


def load_alexnet_init(branch: AlexBranch, path: str | Path) -> list[str]:
    """Initialise the five convolutions from a local AlexNet state dict (``--init PATH``).

    Accepts a torch ``state_dict`` (or a checkpoint with a ``state_dict``/``model`` entry) or an
    ``.npz``: the first five 4-D tensors in key order are conv1..conv5 and the 1-D tensor that
    follows each is its bias. Works with torchvision's 64/192/384/256/256 plan and with the
    paper's 96/256/384/384/256 plan, including Caffe's grouped conv2/4/5 (weights with half the
    input channels), which become the equivalent block-diagonal dense weights. Returns the keys
    used. Raises ``ValueError`` on a shape that does not fit the branch's plan.
    """
    path = Path(path)
    if path.suffix == ".npz":
        import numpy as np

        with np.load(path) as z:
            state: dict[str, torch.Tensor] = {k: torch.from_numpy(z[k]) for k in z.files}
    else:
        loaded = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(loaded, dict) and "state_dict" in loaded:
            loaded = loaded["state_dict"]
        elif isinstance(loaded, dict) and "model" in loaded and isinstance(loaded["model"], dict):
            loaded = loaded["model"]
        state = dict(loaded)
    keys = list(state)
    pairs: list[tuple[str, str | None]] = []
    for i, k in enumerate(keys):
        if state[k].ndim == 4:
            bias = None
            if i + 1 < len(keys) and state[keys[i + 1]].ndim == 1:
                bias = keys[i + 1]
            pairs.append((k, bias))
        if len(pairs) == 5:
            break
    if len(pairs) < 5:
        raise ValueError(
            f"{path}: found {len(pairs)} convolution weights, expected 5 (AlexNet conv1..conv5)"
        )
    used = []
    for conv, (wk, bk) in zip(branch.convs(), pairs):
        w = state[wk].float()
        expected = tuple(conv.weight.shape)
        if (
            w.shape[0] == expected[0]
            and w.shape[2:] == expected[2:]
            and w.shape[1] * 2 == expected[1]
        ):
            w = _ungroup(w, 2)
        if tuple(w.shape) != expected:
            raise ValueError(
                f"{path}: {wk} has shape {tuple(state[wk].shape)}, the branch expects {expected} "
                "(choose the matching --plan: paper 96/256/384/384/256 or torchvision 64/192/384/256/256)"
            )
        with torch.no_grad():
            conv.weight.copy_(w)
            if bk is not None and conv.bias is not None:
                b = state[bk].float()
                if tuple(b.shape) != tuple(conv.bias.shape):
                    raise ValueError(
                        f"{path}: bias {bk} has shape {tuple(b.shape)}, expected {tuple(conv.bias.shape)}"
                    )
                conv.bias.copy_(b)
        used += [wk] + ([bk] if bk else [])
    return used


def _ungroup(w: torch.Tensor, groups: int) -> torch.Tensor:
    """Dense weight equal to a grouped convolution's: block-diagonal over the groups."""
    out_c, in_g = w.shape[0], w.shape[1]
    dense = torch.zeros(out_c, in_g * groups, *w.shape[2:], dtype=w.dtype)
    per = out_c // groups
    for g in range(groups):
        dense[g * per : (g + 1) * per, g * in_g : (g + 1) * in_g] = w[g * per : (g + 1) * per]
    return dense
