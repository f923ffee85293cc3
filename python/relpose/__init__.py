"""relpose: relative camera pose estimation from two images.

The Rust core (``relpose._relpose``) does the work; this package gives it a Python face.
Conventions: world->camera poses ``x_cam = R x_world + t``; the relative pose of a pair
maps camera 1 to camera 2, ``x_2 = R x_1 + t`` with ``|t| = 1``; quaternions are
(w, x, y, z) with ``w >= 0``; angles are in degrees.
"""

from relpose import datasets, errors, metrics
from relpose._relpose import RelativePose, __version__
from relpose.errors import RelposeError

__all__ = ["RelativePose", "RelposeError", "__version__", "datasets", "errors", "metrics"]
