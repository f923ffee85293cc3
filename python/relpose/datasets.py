"""Dataset readers and frustum-overlap pairs, implemented by the Rust core.

Every reader returns a :class:`Scene` of :class:`View` objects whose cameras follow the
project convention (world -> camera ``x_cam = R x_world + t``, OpenCV axes). Pairs come
from ``scene.pairs(min_overlap=...)`` as dicts in the pair-list format of docs/FORMATS.md.
"""

from relpose._relpose import (
    DEFAULT_MIN_OVERLAP,
    Scene,
    View,
    load,
    load_bundler,
    load_dtu,
    load_dtu_rig,
    load_middlebury,
    load_mvsnet,
)
__all__ = [
    "DEFAULT_MIN_OVERLAP",
    "Scene",
    "View",
    "load",
    "load_bundler",
    "load_dtu",
    "load_dtu_rig",
    "load_middlebury",
    "load_mvsnet",
]
