"""Synthetic image pairs with exact ground truth, rendered by the Rust core.

``synth_pairs`` calls the compiled ``relpose._relpose.synth_pairs`` (rendering runs in
Rust on all cores, without the GIL); this module only gives it a typed signature.
``skimage_textures_dir`` is the folder of photographs that ships with scikit-image, for use
as ``textures_dir``.
"""

from __future__ import annotations

from typing import Any

from relpose import _relpose

__all__ = ["synth_pairs", "skimage_textures_dir"]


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
) -> dict[str, Any]:
    """Samples ``start .. start + count`` of the stream of ``seed`` as numpy arrays.

    ``family``: ``"object"``, ``"free"`` or ``"mixed"``; ``rig`` (object family):
    ``"dtu49"``, ``"dtu64"``, ``"ring"``, ``"cap"`` or ``"random"``. Keys of the result
    (N = count): ``image_a``/``image_b`` uint8 (N, H, W, 3); ``q`` (N, 4) w >= 0 and ``t``
    (N, 3) unit, the relative pose A -> B (``x_b = R x_a + t``); ``k_a``/``k_b`` (N, 3, 3)
    for the W x H images; ``pose_a``/``pose_b`` (N, 3, 4) world-to-camera ``[R | t]``;
    ``textured`` bool (N,); ``baseline`` (N,) over the viewing distance; ``baseline_m``
    (N,) metres; ``rotation_deg`` (N,); ``index`` int64 (N,); ``rig`` and ``family`` lists
    of str. See ``relpose._relpose.synth_pairs.__doc__`` for details.
    """
    result: dict[str, Any] = _relpose.synth_pairs(
        seed,
        start,
        count,
        width,
        height,
        family=family,
        rig=rig,
        textureless_share=textureless_share,
        textures_dir=textures_dir,
        supersample=supersample,
        noise=noise,
        photo_share=photo_share,
    )
    return result


def skimage_textures_dir() -> str:
    """The folder of scikit-image's bundled sample photographs (needs scikit-image)."""
    import skimage.data  # imported lazily: scikit-image is a training-only dependency

    return str(skimage.data.data_dir)
