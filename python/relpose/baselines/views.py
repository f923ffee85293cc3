"""Images at the evaluation size, with the intrinsics for that size."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from relpose import _relpose

__all__ = ["EvalSize", "load_image", "resize_view", "resized_intrinsics"]


def resized_intrinsics(
    k: np.ndarray, size_from: tuple[int, int], size_to: tuple[int, int]
) -> np.ndarray:
    """K for an image squashed from ``size_from`` to ``size_to`` (both (width, height)).

    The core's ``Camera::resized`` convention, ``u' = s (u + 0.5) - 0.5`` per axis, computed
    by the core.
    """
    return _relpose.resized_intrinsics(
        np.asarray(k, dtype=np.float64).reshape(3, 3), tuple(size_from), tuple(size_to)
    )


class EvalSize:
    """The size images are evaluated at: ``full`` (as stored) or a fixed ``WxH`` squash."""

    def __init__(self, spec: str) -> None:
        self.spec = spec
        if spec == "full":
            self.size: tuple[int, int] | None = None
            return
        try:
            w, h = (int(v) for v in spec.lower().split("x"))
        except ValueError as err:
            raise ValueError(
                f"image size must be 'full' or WxH like 227x227, got {spec!r}"
            ) from err
        if w <= 0 or h <= 0:
            raise ValueError(f"image size must be positive, got {spec!r}")
        self.size = (w, h)

    def __str__(self) -> str:
        return self.spec

    def apply(self, image: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The image and K at this size."""
        if self.size is None:
            return image, np.asarray(k, dtype=np.float64).reshape(3, 3)
        return resize_view(image, k, *self.size)


def resize_view(
    image: np.ndarray, k: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """The image squashed (per axis) to ``width x height`` and its intrinsics."""
    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image, np.asarray(k, dtype=np.float64).reshape(3, 3)
    shrinking = width * height < w * h
    resized = cv2.resize(
        image, (width, height), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    )
    return resized, resized_intrinsics(k, (w, h), (width, height))


def load_image(path: str | Path) -> np.ndarray:
    """A colour image as ``H x W x 3`` BGR ``uint8``, upright (``cv2.imread`` applies the EXIF
    orientation, as the core's decoder does); raises ``FileNotFoundError``."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return image
