"""Synthetic image pairs with exact ground truth (rendered by the Rust core).

``synth_pairs`` is the compiled ``relpose._relpose.synth_pairs``; see its docstring for the
full signature and the returned arrays. ``skimage_textures_dir`` gives the folder of
photographs that ships with scikit-image, for use as ``textures_dir``.
"""

from __future__ import annotations

from relpose._relpose import synth_pairs

__all__ = ["synth_pairs", "skimage_textures_dir"]


def skimage_textures_dir() -> str:
    """The folder of scikit-image's bundled sample photographs (needs scikit-image)."""
    import skimage  # imported lazily: scikit-image is a training-only dependency

    return str(skimage.data_dir)
