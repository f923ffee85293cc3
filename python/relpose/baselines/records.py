"""Pair lists in, estimate records out (docs/FORMATS.md "Pair list" and "Estimates").

Errors come from the Rust core (``relpose.metrics``); a failed estimate is recorded with
``q``/``t`` null and ROE = RTE = 180 degrees, so that it is never a missing row.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from relpose import _relpose, metrics
from relpose.baselines.estimate import Estimate

__all__ = [
    "FAILURE_DEG",
    "Pair",
    "pair_key",
    "read_estimates",
    "read_estimates_csv",
    "read_pairs",
    "record",
    "to_estimate",
    "write_estimates",
    "write_estimates_csv",
    "write_pairs",
]

FAILURE_DEG: float = metrics.FAILURE_ERROR_DEG
"""The error a failed estimate counts as, in degrees (the core's, 180)."""

Pair = dict[str, Any]
"""One pair-list entry, as read from JSON."""


def read_pairs(path: str | Path) -> list[Pair]:
    """A pair list (JSON array written by ``relpose pairs``, or its CSV / Parquet), read by the core;
    relative image paths are taken relative to the list's folder."""
    path = Path(path)
    pairs = list(_relpose.read_pairs(path, images_dir=path.resolve().parent))
    for i, p in enumerate(pairs):
        missing = [
            k for k in ("id_a", "id_b", "k_a", "k_b", "size_a", "size_b") if p.get(k) is None
        ]
        if missing:
            raise ValueError(f"{path}: pair {i} lacks {', '.join(missing)}")
    return pairs


def pair_key(entry: Pair) -> tuple[Any, ...]:
    """What identifies a pair across a pair list and estimate files: the view ids and the
    images' file names (so relative and absolute paths to the same image agree)."""
    images = tuple(
        None if entry.get(k) is None else Path(str(entry[k])).name for k in ("image_a", "image_b")
    )
    return (str(entry.get("id_a")), str(entry.get("id_b")), *images)


def _floats(v: Any) -> list[float] | None:
    return None if v is None else [float(x) for x in np.asarray(v, dtype=np.float64).reshape(-1)]


def record(method: str, pair: Pair, estimate: Estimate) -> dict[str, Any]:
    """The estimate record of one method on one pair, errors included when the pair has ground
    truth: built by the core (``relpose._relpose.estimate_record``, the builder of
    ``relpose eval``)."""
    failed = bool(estimate.failed or estimate.q is None or estimate.t is None)
    return _relpose.estimate_record(
        method,
        {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in pair.items()},
        None if failed else _floats(estimate.q),
        None if failed else _floats(estimate.t),
        float(estimate.time_ms),
        estimate.inliers,
    )


def to_estimate(rec: dict[str, Any]) -> Estimate:
    """The :class:`Estimate` a record holds."""
    failed = bool(rec.get("failed")) or rec.get("q") is None or rec.get("t") is None
    if failed:
        return Estimate.failure(float(rec.get("time_ms") or 0.0), rec.get("inliers"))
    return Estimate(
        q=np.asarray(rec["q"], dtype=np.float64),
        t=np.asarray(rec["t"], dtype=np.float64),
        inliers=rec.get("inliers"),
        failed=False,
        time_ms=float(rec.get("time_ms") or 0.0),
    )


def write_estimates(path: str | Path, records: Sequence[dict[str, Any]]) -> None:
    """Writes records as the Estimates JSON array (CSV / Parquet for a ``.csv`` / ``.parquet``
    path), by the core."""
    _relpose.write_estimates(Path(path), list(records))


def write_pairs(path: str | Path, pairs: Sequence[Pair]) -> None:
    """Writes a pair list (JSON array, as ``relpose pairs`` does; CSV or Parquet for a
    ``.csv`` / ``.parquet`` path, by the core, with the fields of docs/FORMATS.md)."""
    if Path(path).suffix.lower() in (".csv", ".parquet", ".pq"):
        _relpose.write_pairs(Path(path), list(pairs))
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # atomically, as the core writes: a temporary file beside it, then renamed over it
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("w") as f:
            json.dump(list(pairs), f, indent=1)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_estimates(path: str | Path) -> list[dict[str, Any]]:
    """Estimate records (JSON array, or CSV / Parquet by extension) read by the core."""
    return list(_relpose.read_estimates(Path(path)))


def write_estimates_csv(path: str | Path, records: Iterable[dict[str, Any]]) -> None:
    """Writes records as CSV (one row per record, vectors flattened; null is an empty cell)."""
    path = Path(path)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"{path}: a CSV estimates file must end in .csv")
    _relpose.write_estimates(path, list(records))


def read_estimates_csv(path: str | Path) -> list[dict[str, Any]]:
    """Records back from :func:`write_estimates_csv`'s CSV."""
    return list(_relpose.read_estimates(Path(path)))
