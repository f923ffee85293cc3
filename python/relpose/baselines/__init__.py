"""Classical and learned-feature relative pose baselines (CPU only).

Every method maps two images and their intrinsics to an :class:`Estimate` in the project
convention: ``x_b = R x_a + t`` (camera a to camera b), ``q`` the Hamilton quaternion
(w, x, y, z) of ``R`` with ``w >= 0`` and ``|t| = 1``. A method that finds no pose returns a
failed estimate (``q`` and ``t`` are ``None``); every summary counts it as 180 degrees.

Methods are named ``detector+solver``:

- detectors: ``orb``, ``sift`` (OpenCV, Lowe ratio-test matching), ``xfeat`` (XFeat, mutual
  nearest neighbours), ``xfeat-lg`` (XFeat + LighterGlue);
- solvers: ``5pt`` (``cv2.findEssentialMat`` with RANSAC, then ``cv2.recoverPose``), ``magsac``
  (the same with ``cv2.USAC_MAGSAC``), ``poselib`` (PoseLib LO-RANSAC five-point with
  non-linear refinement), ``relpose`` (the core's own LO-RANSAC five-point solver with robust
  refinement, :func:`relpose.geometry.estimate_relative_pose`, on the same matches).

SURF is not offered: the installed OpenCV is built without the non-free ``xfeatures2d``.
Images are ``uint8`` arrays, ``H x W`` (grey) or ``H x W x 3`` (BGR, as ``cv2.imread`` gives),
in the size the intrinsics are for; :func:`resize_view` gives another size and its K.

>>> est = estimator("sift+5pt").estimate(img_a, img_b, k_a, k_b)  # doctest: +SKIP
"""

from relpose.baselines.estimate import Estimate, pose_to_estimate, quaternion_from_matrix
from relpose.baselines.features import Features, MatchedPoints, OpenCvDetector, XFeatDetector
from relpose.baselines.methods import DETECTORS, METHODS, SOLVERS, PairEstimator, estimator
from relpose.baselines.solvers import solve_opencv, solve_poselib, solve_relpose
from relpose.baselines.views import EvalSize, load_image, resize_view, resized_intrinsics

__all__ = [
    "DETECTORS",
    "METHODS",
    "SOLVERS",
    "Estimate",
    "EvalSize",
    "Features",
    "MatchedPoints",
    "OpenCvDetector",
    "PairEstimator",
    "XFeatDetector",
    "estimator",
    "load_image",
    "pose_to_estimate",
    "quaternion_from_matrix",
    "resize_view",
    "resized_intrinsics",
    "solve_opencv",
    "solve_poselib",
    "solve_relpose",
]
