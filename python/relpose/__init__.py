"""relpose: relative camera pose estimation from two images.

The Rust core (``relpose._relpose``) does the work; this package gives it a Python face.
Conventions: world->camera poses ``x_cam = R x_world + t``; the relative pose of a pair
maps camera 1 to camera 2, ``x_2 = R x_1 + t`` with ``|t| = 1``; quaternions are
(w, x, y, z) with ``w >= 0``; angles are in degrees.

>>> import relpose
>>> est = relpose.Estimator()            # two-stage (as `relpose infer`): the embedded CNN + XFeat
>>> e = est.estimate("a.jpg", "b.jpg")   # paths, numpy arrays or PIL images
>>> e.q, e.t, e.R, e.rotation_deg
>>> e = est.estimate("a.jpg", "b.jpg", K_a=(fx, fy, cx, cy), K_b=K_b)   # K: 3x3 or fx,fy,cx,cy
>>> e.source, e.confidence, e.intrinsics  # "matches" | "cnn", [0, 1], "given" | "exif" | ...
>>> cnn = relpose.Estimator(method="cnn")  # the Siamese CNN alone (fastest; embed_batch etc.)
"""

from relpose import datasets, errors, features, geometry, metrics, retrieval, synth
from relpose._relpose import (
    Estimator,
    PoseEstimate,
    RelativePose,
    __version__,
    input_policy_metadata,
    load_image,
    prepare_image,
)
from relpose.errors import RelposeError

__all__ = [
    "Estimator",
    "PoseEstimate",
    "RelativePose",
    "RelposeError",
    "__version__",
    "datasets",
    "errors",
    "features",
    "geometry",
    "input_policy_metadata",
    "load_image",
    "metrics",
    "prepare_image",
    "retrieval",
    "synth",
]
