"""Candidate pairs of images without poses, by image retrieval (docs/FORMATS.md "Pair list").

The Rust core does the work (``relpose_core::retrieval``, as ``relpose pairs --images DIR
--retrieval K``): every image is encoded once by the model's encoder, its descriptor is the
L2-normalised embedding, and each image's ``k`` most similar others (cosine) become candidate
pairs, each unordered pair once; exact up to ``exact_max`` images, an HNSW index above.

>>> from relpose.retrieval import retrieval_pairs
>>> pairs = retrieval_pairs("photos/", k=5)       # pair-list dicts, no ground truth
>>> from relpose.baselines.records import write_pairs
>>> write_pairs("candidates.parquet", pairs)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from relpose import _relpose
from relpose._relpose import Estimator

__all__ = ["DEFAULT_EXACT_MAX", "retrieval_pairs"]

DEFAULT_EXACT_MAX: int = 2000
"""Up to this many images the search is exact (the core's ``DEFAULT_EXACT_MAX``)."""


def retrieval_pairs(
    images: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    k: int,
    estimator: Estimator | None = None,
    *,
    exact_max: int = DEFAULT_EXACT_MAX,
    scene: str | None = None,
    keep_going: bool = False,
) -> list[dict[str, Any]]:
    """Candidate pairs of ``images`` (a folder, its png/jpg files in name order, or a list
    of image paths): pair-list dicts with ``image_a``/``image_b``, ids (file stems; file names
    where two stems are equal), indices and image sizes, and no ground truth or intrinsics.
    ``estimator`` defaults to the embedded model. With ``keep_going`` an image that cannot be
    read is left out with a warning instead of raising."""
    est = estimator if estimator is not None else Estimator(method="cnn")
    target: Any = os.fspath(images) if isinstance(images, (str, os.PathLike)) else list(images)
    return list(
        _relpose.retrieval_pairs(
            est, target, k, exact_max=exact_max, scene=scene, keep_going=keep_going
        )
    )
