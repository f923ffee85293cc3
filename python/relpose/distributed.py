"""Scale-out inference on Ray Data: a pair list in, estimate records (Parquet) out.

The same records as ``relpose infer --pairs --method M`` (default: the CLI's, two-stage),
spread over a Ray cluster, in one of two shapes:

- ``cnn``: every distinct image is read and encoded once (``map_batches`` over the core's
  encoder, :meth:`relpose.Estimator.embed_batch`), the embedding table is joined to the
  candidate pairs as a broadcast join (put once in the object store, read without a copy by
  every actor of a node, while the pairs stream past), the head runs per pair
  (:meth:`relpose.Estimator.estimate_embedded`), and the records are built by the core
  (``relpose._relpose.estimate_record``).
- ``features`` and ``two-stage``: the list is cut into stretches of consecutive pairs, and
  each actor runs its stretch through the core's estimator as a pair list
  (:meth:`relpose.Estimator.estimate_pairs`: each image of a stretch decoded, encoded and
  detected once).

The records go to one Parquet file, written atomically.

Without an address a local Ray cluster is started (and stopped afterwards); with one
(``--address auto``, ``ray://host:10001``, ``host:6379``) the run goes to that cluster
unchanged. Every worker needs relpose (with the same model, unless the embedded one is used)
and must see the images at the paths the driver resolves (a shared file system).

    python -m relpose.distributed --pairs pairs.json --out estimates.parquet
    python -m relpose.distributed --pairs pairs.json --out estimates.parquet --address auto
    python -m relpose.distributed --pairs pairs.json --out estimates.parquet --method cnn

``ray`` is an optional dependency: ``pip install relpose[distributed]``.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from relpose import _relpose, errors
from relpose._relpose import Estimator, RelativePose
from relpose.errors import RelposeError

__all__ = ["RunStats", "estimate_pairs", "main"]

"""The Parquet columns, in order: those of the estimates CSV (docs/FORMATS.md), every one
nullable; strings, float64, ``failed`` bool, ``inliers`` int64."""


@dataclass(frozen=True)
class RunStats:
    """What a run did and how long it took (seconds of wall time)."""

    pairs: int
    images: int
    encode_s: float
    """``cnn``: reading and encoding the distinct images (a barrier: the embeddings are
    materialised); 0 for the other methods, whose images are read in their stretch."""
    head_s: float
    """``cnn``: gathering and broadcasting the embeddings, the head over the pairs (poses
    gathered on the driver); the other methods: the whole estimate of every stretch."""
    total_s: float
    """From the start of the run until the file is written (Ray start-up not included)."""


def _import_ray() -> Any:
    try:
        import ray
        import ray.data
    except ImportError as e:  # pragma: no cover - exercised where ray is missing
        raise ImportError(
            "relpose.distributed needs Ray Data: pip install 'relpose[distributed]'"
        ) from e
    return ray


class _Encoder:
    """Ray Data callable class: image paths in, embeddings out (one model per actor). A batch
    whose image cannot be read gives one row whose ``error`` is the core's error (class name
    and message; Ray would keep only its traceback text), raised again on the driver."""

    def __init__(self, model: str | None, threads: int, batch_size: int) -> None:
        self.estimator = Estimator(model, threads=threads, batch_size=batch_size, method="cnn")

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        paths = [str(p) for p in batch["path"]]
        try:
            embeddings = self.estimator.embed_batch(paths)
        except RelposeError as e:
            return {
                "image": batch["image"][:1],
                "embedding": np.zeros((1, 1), dtype=np.float32),
                "error": np.array([f"{type(e).__name__}:{e}"]),
            }
        return {
            "image": batch["image"],
            "embedding": embeddings,
            "error": np.array([""] * len(paths)),
        }


def _raise_actor_error(error: str) -> None:
    """Raises the core's error that an actor reported as ``Class:message``."""
    name, _, message = error.partition(":")
    cls = getattr(errors, name, None)
    if not (isinstance(cls, type) and issubclass(cls, RelposeError)):
        cls = RelposeError
    raise cls(message)


class _Head:
    """Ray Data callable class: pairs of image indices in, poses out. ``embeddings`` holds
    the object reference of the (images, D) embedding table (in a list, so that Ray passes
    the reference itself)."""

    def __init__(
        self, model: str | None, threads: int, batch_size: int, embeddings: list[Any]
    ) -> None:
        import ray

        self.estimator = Estimator(model, threads=threads, batch_size=batch_size, method="cnn")
        self.embeddings: np.ndarray = ray.get(embeddings[0])

    def _poses(self, ea: np.ndarray, eb: np.ndarray) -> list[RelativePose | None]:
        try:
            return list(self.estimator.estimate_embedded(ea, eb))
        except _relpose.ModelError:
            # A degenerate output (the only error of the head on valid embeddings) fails
            # its pair, as in `relpose infer --pairs`: find it pair by pair.
            poses: list[RelativePose | None] = []
            for a, b in zip(ea, eb):
                try:
                    poses.append(self.estimator.estimate_embedded(a, b))
                except _relpose.ModelError:
                    poses.append(None)
            return poses

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        ea = self.embeddings[batch["a"]]
        eb = self.embeddings[batch["b"]]
        n = len(batch["pair"])
        q = np.full((n, 4), np.nan)
        t = np.full((n, 3), np.nan)
        for i, pose in enumerate(self._poses(ea, eb)):
            if pose is not None:
                q[i], t[i] = pose.q, pose.t
        return {"pair": batch["pair"], "q": q, "t": t}


class _Stretch:
    """Ray Data callable class of the ``features`` and ``two-stage`` methods: a block of
    pair-list positions in, the core's estimate records (JSON text) out, the block run as one
    pair list. ``pairs`` holds the object reference of the whole list (in a list, so that Ray
    passes the reference itself). An error (an unreadable image) gives one row whose
    ``error`` is the core's, raised again on the driver."""

    def __init__(
        self,
        method: str,
        model: str | None,
        threads: int,
        batch_size: int,
        pairs: list[Any],
        images_dir: str,
    ) -> None:
        import ray

        self.estimator = Estimator(model, threads=threads, batch_size=batch_size, method=method)
        self.pairs: list[dict[str, Any]] = ray.get(pairs[0])
        self.images_dir = images_dir

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        idx = batch["pair"]
        try:
            records = self.estimator.estimate_pairs(
                [self.pairs[int(i)] for i in idx], images_dir=self.images_dir
            )
        except RelposeError as e:
            return {
                "pair": idx[:1],
                "record": np.array([""]),
                "error": np.array([f"{type(e).__name__}:{e}"]),
            }
        return {
            "pair": idx,
            "record": np.array([json.dumps(r) for r in records]),
            "error": np.array([""] * len(idx)),
        }


def _method(model: str | Path | None) -> str:
    """The method name of the records, as `relpose infer --model` names it."""
    if model is None:
        return "cnn:default"
    p = Path(model)
    with contextlib.suppress(OSError):
        p = p.resolve(strict=True)
    return f"cnn:{p.name or p}"


def _check_writable(out: Path) -> None:
    """Fails at once (before any work) when ``out`` cannot be written; the core writes it
    atomically at the end (a temporary file beside it, renamed over it)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    if not os.access(out.parent, os.W_OK):
        raise PermissionError(f"{out.parent}: not writable (for --out {out})")


def _blocks(columns: dict[str, np.ndarray], blocks: int) -> list[Any]:
    """Arrow tables of about equal size, one Ray Data block each."""
    import pyarrow as pa

    n = len(next(iter(columns.values())))
    bounds = np.linspace(0, n, max(1, min(blocks, n)) + 1).astype(int)
    return [
        pa.table({k: v[lo:hi] for k, v in columns.items()})
        for lo, hi in itertools.pairwise(bounds)
        if hi > lo
    ]


def estimate_pairs(
    pairs: str | Path,
    out: str | Path,
    *,
    images_dir: str | Path | None = None,
    address: str | None = None,
    model: str | Path | None = None,
    actors: int | None = None,
    threads: int = 1,
    batch_size: int = 16,
    method: str = "two-stage",
) -> RunStats:
    """Runs ``method`` (``cnn``, ``features`` or ``two-stage``, as ``relpose infer --method``)
    on every pair of the pair list ``pairs`` on Ray and writes the estimate records, in list
    order, to the Parquet file ``out`` (atomically).

    ``images_dir``: what relative image paths are relative to (default: the list's folder, as
    ``relpose infer --pairs``). ``address``: a running Ray cluster (default: a local one, or
    the one this process is already connected to). ``actors``: encoder and head actors each
    (default: the cluster's CPUs over ``threads``); ``threads``: ONNX Runtime threads per actor;
    ``batch_size``: images per encoder run.

    The embedding table (images x D float32; D = 14400 for the embedded model, 57.6 KB an
    image) must fit in each node's object store: about 5.8 GB for 100,000 images.
    """
    if method not in ("cnn", "features", "two-stage"):
        raise ValueError(f"unknown method '{method}' (expected cnn, features or two-stage)")
    ray = _import_ray()
    list_path = Path(pairs)
    out = Path(out)
    if out.resolve() == list_path.resolve():
        raise ValueError(f"--out {out} is the pair list")
    records_in = list(_relpose.read_pairs(list_path))
    if not records_in:
        raise ValueError(f"{list_path}: the pair list is empty")
    root = Path(images_dir) if images_dir is not None else list_path.parent
    resolved = _relpose.read_pairs(list_path, images_dir=root.absolute())
    index_of: dict[str, int] = {}
    jobs = np.empty((len(resolved), 2), dtype=np.int64)
    for k, p in enumerate(resolved):
        for side, name in ((0, "image_a"), (1, "image_b")):
            path = p.get(name)
            if path is None:
                raise ValueError(f"{list_path}: pair {k} has no {name} (null image path)")
            jobs[k, side] = index_of.setdefault(str(path), len(index_of))
    model_arg = None if model is None else str(Path(model).absolute())

    _check_writable(out)
    started_ray = not ray.is_initialized()
    if started_ray:
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            logging_level=logging.WARNING,
        )
    try:
        ctx = ray.data.DataContext.get_current()
        ctx.enable_progress_bars = False
        ctx.print_on_execution_start = False
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        n_actors = actors or max(1, cpus // max(1, threads))
        started = time.perf_counter()
        stage = {
            "compute": ray.data.ActorPoolStrategy(size=n_actors),
            "num_cpus": threads,
            "batch_format": "numpy",
        }
        settings = {"model": model_arg, "threads": threads, "batch_size": batch_size}
        if method != "cnn":
            records = _run_stretches(ray, records_in, root, method, settings, stage, 4 * n_actors)
            done = time.perf_counter()
            _relpose.write_estimates(out, records)
            return RunStats(
                pairs=len(jobs),
                images=len(index_of),
                encode_s=0.0,
                head_s=done - started,
                total_s=time.perf_counter() - started,
            )
        paths = np.array(list(index_of), dtype=object)
        images = ray.data.from_arrow(
            _blocks({"image": np.arange(len(paths)), "path": paths}, 4 * n_actors)
        )
        encoded_ds = images.map_batches(
            _Encoder, batch_size=batch_size, fn_constructor_kwargs=settings, **stage
        )
        table: np.ndarray | None = None
        for batch in encoded_ds.iter_batches(batch_format="numpy", batch_size=None):
            if batch["error"][0]:
                _raise_actor_error(str(batch["error"][0]))
            emb = np.asarray(batch["embedding"], dtype=np.float32)
            if table is None:
                table = np.empty((len(paths), emb.shape[1]), dtype=np.float32)
            table[batch["image"]] = emb
        if table is None:  # pragma: no cover - at least one pair, so one image
            raise RuntimeError("no image was encoded")
        # The join: the embedding table is broadcast through the object store (one
        # read-only copy per node, shared by its actors); the pairs stream past it.
        table_ref = ray.put(table)
        del table
        encoded = time.perf_counter()
        pair_ds = ray.data.from_arrow(
            _blocks(
                {"pair": np.arange(len(jobs)), "a": jobs[:, 0], "b": jobs[:, 1]},
                4 * n_actors,
            )
        )
        poses = pair_ds.map_batches(
            _Head,
            batch_size=8 * batch_size,
            fn_constructor_kwargs={**settings, "embeddings": [table_ref]},
            **stage,
        )
        q = np.full((len(jobs), 4), np.nan)
        t = np.full((len(jobs), 3), np.nan)
        for batch in poses.iter_batches(batch_format="numpy", batch_size=None):
            idx = batch["pair"]
            q[idx], t[idx] = batch["q"], batch["t"]
        done = time.perf_counter()
    finally:
        if started_ray:
            ray.shutdown()
    per_pair_ms = (done - started) * 1e3 / len(jobs)
    method = _method(model)
    # The core's record of each pair (a failure where the head gave no pose): its poses are
    # the core's, normalised by the head, and recorded as given.
    found = ~np.isnan(q[:, 0])
    records = [
        _relpose.estimate_record(
            method, pair, qi.tolist() if ok else None, ti.tolist() if ok else None, per_pair_ms
        )
        for pair, qi, ti, ok in zip(records_in, q, t, found, strict=True)
    ]
    _relpose.write_estimates(out, records)
    return RunStats(
        pairs=len(jobs),
        images=len(index_of),
        encode_s=encoded - started,
        head_s=done - encoded,
        total_s=time.perf_counter() - started,
    )


def _run_stretches(
    ray: Any,
    pairs: list[dict[str, Any]],
    root: Path,
    method: str,
    settings: dict[str, Any],
    stage: dict[str, Any],
    blocks: int,
) -> list[dict[str, Any]]:
    """The records of ``features`` / ``two-stage``: the list cut into ``blocks`` stretches of
    consecutive pairs (neighbouring pairs share images), each run by an actor."""
    pairs_ref = ray.put(pairs)
    rows = ray.data.from_arrow(_blocks({"pair": np.arange(len(pairs))}, blocks))
    out = rows.map_batches(
        _Stretch,
        batch_size=None,
        fn_constructor_kwargs={
            **settings,
            "method": method,
            "pairs": [pairs_ref],
            "images_dir": str(root.absolute()),
        },
        **stage,
    )
    records: list[dict[str, Any] | None] = [None] * len(pairs)
    for batch in out.iter_batches(batch_format="numpy", batch_size=None):
        if batch["error"][0]:
            _raise_actor_error(str(batch["error"][0]))
        for i, text in zip(batch["pair"], batch["record"], strict=True):
            records[int(i)] = json.loads(str(text))
    missing = [i for i, r in enumerate(records) if r is None]
    if missing:  # pragma: no cover - every block comes back or raises
        raise RuntimeError(f"no record came back for pairs {missing[:5]}")
    return [r for r in records if r is not None]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m relpose.distributed``: the command line of :func:`estimate_pairs`."""
    ap = argparse.ArgumentParser(
        prog="python -m relpose.distributed",
        description="Estimate the relative pose of every pair of a pair list on a Ray cluster "
        "(each image encoded once) and write the estimate records as Parquet.",
    )
    ap.add_argument("--pairs", required=True, type=Path, help="pair list (JSON or CSV)")
    ap.add_argument("--out", required=True, type=Path, help="estimates file (.parquet)")
    ap.add_argument(
        "--images", type=Path, help="folder of relative image paths (default: the list's)"
    )
    ap.add_argument(
        "--address",
        help="a running Ray cluster (auto, HOST:PORT, ray://HOST:10001); default: local",
    )
    ap.add_argument(
        "--method",
        choices=("cnn", "features", "two-stage"),
        default="two-stage",
        help="the estimator, as relpose infer --method (default: two-stage)",
    )
    ap.add_argument("--model", type=Path, help="model folder (default: the embedded model)")
    ap.add_argument(
        "--actors", type=int, help="encoder and head actors each (default: CPUs / threads)"
    )
    ap.add_argument("--threads", type=int, default=1, help="ONNX Runtime threads per actor")
    ap.add_argument("--batch-size", type=int, default=16, help="images per encoder run")
    args = ap.parse_args(argv)
    if args.out.suffix.lower() != ".parquet":
        ap.error(f"--out {args.out} must end in .parquet")
    for name in ("actors", "threads", "batch_size"):
        value = getattr(args, name)
        if value is not None and value < 1:
            ap.error(f"--{name.replace('_', '-')} must be at least 1, got {value}")
    with contextlib.suppress(ImportError):
        import ray.data  # noqa: F401  (its loggers exist once imported)

        # Ray Data's progress notes are not this command's output.
        logging.getLogger("ray.data").setLevel(logging.ERROR)
    try:
        stats = estimate_pairs(
            args.pairs,
            args.out,
            images_dir=args.images,
            address=args.address,
            model=args.model,
            actors=args.actors,
            threads=args.threads,
            batch_size=args.batch_size,
            method=args.method,
        )
    except (OSError, ValueError, RuntimeError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(
        f"{stats.pairs} pairs over {stats.images} images in {stats.total_s:.2f} s "
        f"({stats.pairs / max(stats.total_s, 1e-9):.1f} pairs/s; encoding {stats.encode_s:.2f} s, "
        f"{'join + head' if args.method == 'cnn' else args.method} {stats.head_s:.2f} s) "
        f"-> {args.out}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    # Through the package's module (not this __main__), so that Ray pickles the stage classes
    # by reference, as workers import them.
    from relpose.distributed import main as _main

    sys.exit(_main())
