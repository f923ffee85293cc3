# Type stubs of the compiled core (checked against it by tests/test_stubs.py with mypy.stubtest).
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any, final

import numpy as np
import numpy.typing as npt
from typing_extensions import disjoint_base

__version__: str
__all__ = [
    "DEFAULT_MIN_OVERLAP",
    "FAILURE_ERROR_DEG",
    "CheckpointError",
    "DatasetError",
    "DatasetNotFoundError",
    "Estimator",
    "Features",
    "GeometryError",
    "ImageError",
    "MetricsError",
    "ModelError",
    "PairsError",
    "PoseEstimate",
    "RecordsError",
    "RelativePose",
    "RelposeError",
    "RelposeFileNotFoundError",
    "Scene",
    "SynthError",
    "TwoViewEstimate",
    "View",
    "XFeat",
    "__version__",
    "cumulative_curve",
    "decompose_essential",
    "eight_point",
    "essential_from_pose",
    "estimate_record",
    "estimate_relative_pose",
    "estimate_shared_focal_relative_pose",
    "five_point",
    "input_policy_metadata",
    "load",
    "load_bundler",
    "load_colmap",
    "load_dtu",
    "load_dtu_rig",
    "load_image",
    "load_middlebury",
    "load_mvsnet",
    "match_descriptors",
    "prepare_image",
    "read_estimates",
    "read_pairs",
    "resized_intrinsics",
    "retrieval_pairs",
    "rotation_error_deg",
    "rotation_errors_deg",
    "run_cli",
    "seven_point",
    "shared_focal_from_fundamental",
    "summarise",
    "summary",
    "synth_pairs",
    "translation_angle_error_deg",
    "translation_angle_errors_deg",
    "write_curves",
    "write_estimates",
    "write_pairs",
    "write_summaries",
]
DEFAULT_MIN_OVERLAP: float
FAILURE_ERROR_DEG: float

_Path = str | PathLike[str]
_Image = _Path | npt.NDArray[Any] | Any
_F64 = npt.NDArray[np.float64]

class RelposeError(Exception): ...
class CheckpointError(RelposeError, ValueError): ...
class DatasetError(RelposeError, ValueError): ...
class DatasetNotFoundError(DatasetError, FileNotFoundError): ...
class RelposeFileNotFoundError(RelposeError, FileNotFoundError): ...
class GeometryError(RelposeError, ValueError): ...
class MetricsError(RelposeError, ValueError): ...
class PairsError(RelposeError, ValueError): ...
class RecordsError(RelposeError, ValueError): ...
class ImageError(RelposeError, ValueError): ...
class ModelError(RelposeError, RuntimeError): ...
class SynthError(RelposeError, ValueError): ...

@disjoint_base
class RelativePose:
    def __new__(cls, q: Sequence[float], t: Sequence[float]) -> RelativePose: ...
    @staticmethod
    def from_rt(r: Sequence[Sequence[float]], t: Sequence[float]) -> RelativePose: ...
    @staticmethod
    def between(
        r1: Sequence[Sequence[float]],
        t1: Sequence[float],
        r2: Sequence[Sequence[float]],
        t2: Sequence[float],
    ) -> RelativePose: ...
    @property
    def q(self) -> _F64: ...
    @property
    def t(self) -> _F64: ...
    @property
    def R(self) -> _F64: ...
    @property
    def rotation_deg(self) -> float: ...
    def as_matrix(self) -> _F64: ...
    def inverse(self) -> RelativePose: ...
    def compose(self, other: RelativePose) -> RelativePose: ...
    def __eq__(self, value: object, /) -> bool: ...

@final
class PoseEstimate(RelativePose):
    @property
    def method(self) -> str: ...
    @property
    def source(self) -> str | None: ...
    @property
    def confidence(self) -> float | None: ...
    @property
    def intrinsics(self) -> str | None: ...
    @property
    def degeneracy(self) -> str | None: ...
    @property
    def inliers(self) -> int | None: ...
    @property
    def time_ms(self) -> float: ...
    @property
    def record(self) -> dict[str, Any]: ...
    @property
    def matches(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def inlier_mask(self) -> npt.NDArray[np.bool_] | None: ...
    @property
    def match_scores(self) -> npt.NDArray[np.float32] | None: ...
    @property
    def K_a(self) -> npt.NDArray[np.float64] | None: ...
    @property
    def K_b(self) -> npt.NDArray[np.float64] | None: ...
    def draw(
        self,
        path: _Path,
        a: _Image | None = None,
        b: _Image | None = None,
        channels: str = "rgb",
        height: int = 600,
    ) -> None: ...

_K = npt.NDArray[Any] | Sequence[float] | Sequence[Sequence[float]]

@final
class Estimator:
    def __new__(
        cls,
        model: _Path | None = None,
        threads: int | None = None,
        batch_size: int = 16,
        runtime: _Path | None = None,
        method: str = "two-stage",
        intrinsics: Sequence[float] | None = None,
        intrinsics_file: _Path | None = None,
        exif: bool = True,
        keypoints: int = 2048,
        max_keypoints: int = 4096,
        feature_max_side: int | None = 1600,  # None: the stored size
        min_match_score: float = 0.4,
        matcher: str = "lighterglue",
        match_threshold: float | None = None,
        focal_support: float = 0.9,
        prior_focal: float = 1.0,
        min_inliers: int = 0,
    ) -> Estimator: ...
    @property
    def info(self) -> dict[str, Any]: ...
    @property
    def method(self) -> str: ...
    def prepare(self, image: _Image, channels: str = "rgb") -> npt.NDArray[np.float32]: ...
    def estimate(
        self,
        a: _Image,
        b: _Image,
        K_a: _K | None = None,
        K_b: _K | None = None,
        channels: str = "rgb",
    ) -> PoseEstimate: ...
    def estimate_pairs(
        self,
        pairs: _Path | Sequence[dict[str, Any]],
        images_dir: _Path | None = None,
        keep_going: bool = False,
    ) -> list[dict[str, Any]]: ...
    def export_colmap(
        self,
        pairs: _Path | Sequence[dict[str, Any]],
        out: _Path,
        images_dir: _Path | None = None,
        image_root: _Path | None = None,
        keep_going: bool = False,
    ) -> dict[str, Any]: ...
    def estimate_batch(
        self,
        pairs: Sequence[tuple[_Image, _Image]],
        keep_going: bool = False,
        channels: str = "rgb",
    ) -> list[PoseEstimate | None]: ...
    def embed(self, image: _Image, channels: str = "rgb") -> npt.NDArray[np.float32]: ...
    def embed_batch(
        self, images: Sequence[_Image], channels: str = "rgb"
    ) -> npt.NDArray[np.float32]: ...
    def estimate_embedded(self, a: npt.NDArray[np.float32], b: npt.NDArray[np.float32]) -> Any: ...

@final
class View:
    @property
    def id(self) -> str: ...
    @property
    def image(self) -> PathLike[str] | None: ...
    @property
    def K(self) -> _F64: ...
    @property
    def R(self) -> _F64: ...
    @property
    def t(self) -> _F64: ...
    @property
    def center(self) -> _F64: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def depth_range(self) -> tuple[float, float] | None: ...
    @property
    def distortion(self) -> dict[str, Any] | None: ...

@final
class Scene:
    @property
    def name(self) -> str: ...
    @property
    def views(self) -> list[View]: ...
    def __len__(self) -> int: ...
    def __getitem__(self, key: int, /) -> View: ...
    @property
    def has_covisibility(self) -> bool: ...
    def pairs(
        self,
        min_overlap: float = ...,
        near: float | None = None,
        far: float | None = None,
        covisibility: bool = False,
    ) -> list[dict[str, Any]]: ...

def run_cli(argv: Sequence[str | PathLike[str]]) -> int: ...
def load(path: _Path) -> Scene: ...
def load_bundler(path: _Path) -> Scene: ...
def load_colmap(path: _Path) -> Scene: ...
def load_dtu(scan: _Path, calib: _Path | None = None, light: str | None = None) -> Scene: ...
def load_dtu_rig(calib: _Path | None = None, positions: int = 49) -> Scene: ...
def load_middlebury(path: _Path) -> Scene: ...
def load_mvsnet(path: _Path) -> Scene: ...
def load_image(path: _Path) -> npt.NDArray[np.uint8]: ...
def prepare_image(
    image: npt.NDArray[np.uint8],
    width: int,
    height: int,
    resize: str = "squash",
    shorter: int | None = None,
    mean: tuple[float, float, float] = ...,
    std: tuple[float, float, float] = ...,
    crop_offset: tuple[int, int] | None = None,
) -> npt.NDArray[np.float32]: ...
def input_policy_metadata(
    width: int,
    height: int,
    resize: str = "squash",
    shorter: int | None = None,
    mean: tuple[float, float, float] = ...,
    std: tuple[float, float, float] = ...,
) -> dict[str, str]: ...
def read_pairs(path: _Path, images_dir: _Path | None = None) -> list[dict[str, Any]]: ...
def read_estimates(path: _Path) -> list[dict[str, Any]]: ...
def write_estimates(path: _Path, records: Sequence[dict[str, Any]]) -> None: ...
def estimate_record(
    method: str,
    pair: dict[str, Any],
    q: Sequence[float] | None = None,
    t: Sequence[float] | None = None,
    time_ms: float = 0.0,
    inliers: int | None = None,
) -> dict[str, Any]: ...
def summarise(
    records: Sequence[dict[str, Any]], method: str | None = None, set: str | None = None
) -> dict[str, Any]: ...
def write_summaries(path: _Path, summaries: Sequence[dict[str, Any]]) -> None: ...
def write_curves(
    out_dir: _Path,
    methods: dict[str, Sequence[dict[str, Any]]],
    max_deg: float = 180.0,
    stems: tuple[str, str] = ...,
    title: str | None = None,
) -> list[Path]: ...
def write_pairs(path: _Path, pairs: Sequence[dict[str, Any]]) -> None: ...
def retrieval_pairs(
    estimator: Estimator,
    images: _Path | Sequence[_Path],
    k: int,
    exact_max: int = ...,
    scene: str | None = None,
    keep_going: bool = False,
) -> list[dict[str, Any]]: ...
def resized_intrinsics(k: _F64, size_from: tuple[int, int], size_to: tuple[int, int]) -> _F64: ...
def rotation_error_deg(q_est: Sequence[float], q_gt: Sequence[float]) -> float: ...
def translation_angle_error_deg(t_est: Sequence[float], t_gt: Sequence[float]) -> float: ...
def rotation_errors_deg(q_est: npt.NDArray[np.float64], q_gt: npt.NDArray[np.float64]) -> _F64: ...
def translation_angle_errors_deg(
    t_est: npt.NDArray[np.float64], t_gt: npt.NDArray[np.float64]
) -> _F64: ...
def summary(errors: npt.NDArray[np.float64]) -> dict[str, float]: ...
def cumulative_curve(
    errors: npt.NDArray[np.float64], step_deg: float = 1.0, max_deg: float = 180.0
) -> tuple[_F64, _F64]: ...
def synth_pairs(
    seed: int,
    start: int,
    count: int,
    width: int = 227,
    height: int = 227,
    family: str = "mixed",
    rig: str = "random",
    textureless_share: float = 0.3,
    textures_dir: str | None = None,
    supersample: int = 2,
    noise: bool = True,
    photo_share: float = 0.5,
    photo_effects: bool = False,
    specular: bool = False,
) -> dict[str, Any]: ...

# Two-view geometry (relpose.geometry).
_Points = npt.ArrayLike

@final
class TwoViewEstimate:
    @property
    def pose(self) -> RelativePose: ...
    @property
    def inliers(self) -> npt.NDArray[np.bool_]: ...
    @property
    def num_inliers(self) -> int: ...
    @property
    def stats(self) -> dict[str, Any]: ...
    @property
    def degeneracy(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def focal(self) -> float | None: ...

def estimate_relative_pose(
    x1: _Points,
    x2: _Points,
    K1: _Points,
    K2: _Points,
    threshold: float = 1.0,
    prior: RelativePose | None = None,
    seed: int = 0,
    scores: _Points | None = None,
    prior_sigma_deg: float = 10.0,
    prior_weight: float = 1.0,
    prior_filter_sigmas: float = 3.0,
    max_iterations: int = 100000,
    min_iterations: int = 1000,
    success_probability: float = 0.9999,
    local_optimisation: bool = True,
    refine: bool = True,
    loss: str = "cauchy",
    loss_scale: float = 1.0,
    check_degeneracy: bool = True,
) -> TwoViewEstimate: ...
def estimate_shared_focal_relative_pose(
    x1: _Points,
    x2: _Points,
    pp1: tuple[float, float] = ...,
    pp2: tuple[float, float] = ...,
    threshold: float = 1.0,
    seed: int = 0,
    scores: _Points | None = None,
    max_iterations: int = 100000,
    min_iterations: int = 1000,
    success_probability: float = 0.9999,
    local_optimisation: bool = True,
    refine: bool = True,
    loss: str = "cauchy",
    loss_scale: float = 1.0,
) -> TwoViewEstimate: ...
def five_point(x1: _Points, x2: _Points) -> list[_F64]: ...
def eight_point(x1: _Points, x2: _Points) -> _F64 | None: ...
def seven_point(x1: _Points, x2: _Points) -> list[_F64]: ...
def shared_focal_from_fundamental(F: _Points) -> float | None: ...
def decompose_essential(E: _Points) -> list[tuple[_F64, _F64]]: ...
def essential_from_pose(pose: RelativePose) -> _F64: ...

@final
class Features:
    @property
    def keypoints(self) -> npt.NDArray[np.float32]: ...
    @property
    def scores(self) -> npt.NDArray[np.float32]: ...
    @property
    def descriptors(self) -> npt.NDArray[np.float32]: ...
    @property
    def image_size(self) -> tuple[int, int]: ...
    def __len__(self) -> int: ...

@final
class XFeat:
    def __new__(
        cls,
        top_k: int = 4096,
        detection_threshold: float = 0.05,
        max_side: int | None = None,
        threads: int | None = None,
    ) -> XFeat: ...
    def detect(self, image: _Image, channels: str = "rgb") -> Features: ...

def match_descriptors(
    a: npt.NDArray[np.float32],
    b: npt.NDArray[np.float32],
    min_cossim: float | None = None,
    ratio: float | None = None,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float32]]: ...
