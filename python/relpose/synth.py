"""Synthetic image pairs with exact ground truth, rendered by the Rust core.

``synth_pairs`` is the compiled ``relpose._relpose.synth_pairs`` (rendering runs in Rust on
all cores, without the GIL; its signature is typed in ``_relpose.pyi``).
``skimage_textures_dir`` is the folder of photographs that ships with scikit-image, for use
as ``textures_dir``.
"""

from __future__ import annotations

from relpose._relpose import synth_pairs

__all__ = ["skimage_textures_dir", "synth_pairs"]


def skimage_textures_dir() -> str:
    """The folder of scikit-image's bundled sample photographs (needs scikit-image)."""
    import skimage.data  # imported lazily: scikit-image is a training-only dependency

    return str(skimage.data.data_dir)
