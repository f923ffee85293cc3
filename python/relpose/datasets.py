"""Dataset readers and frustum-overlap pairs, implemented by the Rust core.

Every reader returns a :class:`Scene` of :class:`View` objects whose cameras follow the
project convention (world -> camera ``x_cam = R x_world + t``, OpenCV axes). :func:`load`
detects the layout: COLMAP sparse models (``cameras``/``images``/``points3D`` as ``.txt`` or
``.bin``, also a project's ``sparse/0``), MVSNet, Bundler/1DSfM, Strecha (``images/`` +
``gt_dense_cameras/``), Middlebury ``*_par.txt`` and DTU. A view whose camera has lens distortion
(COLMAP's radial, OpenCV, fisheye, ... models) says so in ``View.distortion``; its ``K`` is the
pinhole part. Pairs come from ``scene.pairs(min_overlap=...)`` as dicts in
the pair-list format of docs/FORMATS.md; pairs whose two views share their camera centre have no
translation direction and are left out with a ``UserWarning`` that counts them.
"""

from collections.abc import Iterable
from typing import Any

from relpose._relpose import (
    DEFAULT_MIN_OVERLAP,
    Scene,
    View,
    load,
    load_bundler,
    load_colmap,
    load_dtu,
    load_dtu_rig,
    load_middlebury,
    load_mvsnet,
)

__all__ = [
    "DEFAULT_MIN_OVERLAP",
    "Scene",
    "View",
    "held_out_view",
    "load",
    "load_bundler",
    "load_colmap",
    "load_dtu",
    "load_dtu_rig",
    "load_middlebury",
    "load_mvsnet",
    "view_split",
]


def held_out_view(index: int, every: int) -> bool:
    """Whether view ``index`` (0-based, in the dataset's order) is held out when a scene is split
    by views: every ``every``-th view, starting with the first (``every`` 0: no view).

    Training on a scene with ``python -m relpose.train --real-holdout-every K`` uses only pairs
    of the other views; evaluating with ``--heldout-every K`` (``relpose.report``,
    ``relpose.train.evaluate --heldout-scene``) only pairs of the held-out ones, so no test image
    is ever seen in training."""
    if every < 0 or every == 1:
        raise ValueError(f"the view split needs every = 0 (none) or at least 2, got {every}")
    return every > 0 and index % every == 0


def view_split(pairs: Iterable[Any], every: int, held_out: bool) -> list[Any]:
    """The pairs (dicts with ``index_a``/``index_b``) whose two views are both held out
    (``held_out=True``) or both kept for training (``held_out=False``); pairs across the split
    are in neither."""
    return [
        p
        for p in pairs
        if held_out_view(int(p["index_a"]), every) == held_out
        and held_out_view(int(p["index_b"]), every) == held_out
    ]
