"""Accuracy of an exported model: ``python -m relpose.train.evaluate --model models/default``.

Runs the model folder exactly as shipped (the core's ``Estimator``: its format and signature
checks, preprocessing and batching) and reports median ROE/RTE (degrees) per evaluation set, beside the image-blind baseline (identity rotation
+ the mean translation direction of the training pairs, stored in the model metadata) and, when
``relpose.baselines`` is installed, OpenCV ORB and SIFT + five-point RANSAC at the same image
size. Sets:

* ``synth-<family>:<rig>-textured`` / ``-textureless``: held-out synthetic scenes (a seed that
  neither training nor validation used);
* every ``--pairs FILE`` (a pair list of docs/FORMATS.md, e.g. from ``relpose pairs``) and
  every ``--scene DIR`` (a dataset folder the core reads, paired by frustum overlap).

Writes to ``--out``: ``summary.json`` (the one summary schema of docs/FORMATS.md "Summary",
one entry per set and method, with ``set``), ``summary.md``, ``estimates/<set>.json`` (every
method's estimate records on the set, built by the core as ``relpose eval`` builds them) and
``curves/<set>_roe.{svg,png}``, ``curves/<set>_rte.{svg,png}`` (the core's cumulative curves).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from relpose import _relpose
from relpose._relpose import Estimator
from relpose.train.data import SynthSource, parse_sources, render_synth

TEST_SEED_OFFSET = 2_000_003
IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def _mean_t(metadata: dict[str, str]) -> np.ndarray | None:
    """The mean translation direction of the training pairs (image-blind baseline), if stored."""
    v = metadata.get("relpose.train_mean_t")
    if not v:
        return None
    t = np.array([float(x) for x in v.split(",")])
    return t / np.linalg.norm(t)


@dataclass
class EvalSet:
    """Pairs of one evaluation set: images (HxWx3 uint8, one entry per distinct image) by index."""

    name: str
    images: list[np.ndarray]
    index_a: list[int]
    index_b: list[int]
    q: np.ndarray
    t: np.ndarray
    k: list[np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    pairs: list[dict[str, Any]] = field(default_factory=list)
    """The pair-list entries, where the set comes from a pair list (ids, image paths)."""

    def __len__(self) -> int:
        return len(self.index_a)

    def pair(self, i: int) -> dict[str, Any]:
        """Pair ``i`` as a pair-list entry with its ground truth (what a record is made of)."""
        base = dict(self.pairs[i]) if self.pairs else {"scene": self.name}
        base.setdefault("id_a", str(self.index_a[i]))
        base.setdefault("id_b", str(self.index_b[i]))
        base["q"] = [float(v) for v in self.q[i]]
        base["t"] = [float(v) for v in self.t[i]]
        return {k: v for k, v in base.items() if _is_json(v)}


def synth_sets(
    sources: Sequence[SynthSource],
    seed: int,
    count: int,
    render: tuple[int, int],
    textureless_share: float,
    supersample: int = 1,
) -> list[EvalSet]:
    """Held-out synthetic pairs per source, split into textured and textureless sets."""
    sets = []
    for s in sources:
        d = render_synth(s, seed, 0, count, render, textureless_share, supersample)
        tex = np.asarray(d["textured"], dtype=bool)
        for label, mask in (("textured", tex), ("textureless", ~tex)):
            idx = np.flatnonzero(mask)
            if len(idx) == 0:
                continue
            images = [d["image_a"][i] for i in idx] + [d["image_b"][i] for i in idx]
            n = len(idx)
            k = [np.asarray(d["k_a"][i]).reshape(3, 3) for i in idx] + [
                np.asarray(d["k_b"][i]).reshape(3, 3) for i in idx
            ]
            sets.append(
                EvalSet(
                    f"synth-{s.name}-{label}",
                    images,
                    list(range(n)),
                    list(range(n, 2 * n)),
                    np.asarray(d["q"])[idx],
                    np.asarray(d["t"])[idx],
                    k,
                )
            )
    return sets


def pair_list_set(name: str, pairs: Sequence[dict[str, Any]]) -> EvalSet:
    """An evaluation set from a pair list (docs/FORMATS.md), images loaded by the core."""
    paths: dict[str, int] = {}
    images: list[np.ndarray] = []
    ks: list[np.ndarray] = []
    ia: list[int] = []
    ib: list[int] = []
    for p in pairs:
        for key, kkey, dst in (("image_a", "k_a", ia), ("image_b", "k_b", ib)):
            sp = str(p[key])
            if sp not in paths:
                paths[sp] = len(images)
                images.append(np.asarray(_relpose.load_image(sp)))
                ks.append(np.asarray(p[kkey], dtype=np.float64).reshape(3, 3))
            dst.append(paths[sp])
    q = np.array([p["q"] for p in pairs], dtype=np.float64)
    t = np.array([p["t"] for p in pairs], dtype=np.float64)
    return EvalSet(name, images, ia, ib, q, t, ks, pairs=[dict(p) for p in pairs])


def _is_json(v: Any) -> bool:
    return v is None or isinstance(v, (str, int, float, bool, list, tuple))


def scene_set(path: Path, min_overlap: float, holdout_every: int = 0) -> EvalSet:
    """Frustum-overlap pairs of a dataset folder the core reads; with ``holdout_every`` K only
    the pairs between held-out views (:func:`relpose.datasets.held_out_view`), named
    ``<scene>-heldout<K>``."""
    from relpose import datasets

    scene = datasets.load(path)
    pairs = [dict(p) for p in scene.pairs(min_overlap=min_overlap)]
    name = scene.name
    if holdout_every:
        pairs = datasets.view_split(pairs, holdout_every, held_out=True)
        name = f"{name}-heldout{holdout_every}"
    if not pairs:
        raise ValueError(
            f"{path}: no pairs with frustum overlap >= {min_overlap}"
            + (f" between held-out views (every {holdout_every})" if holdout_every else "")
        )
    return pair_list_set(name, pairs)


Record = dict[str, Any]
Summary = dict[str, Any]


def _records(
    method: str,
    s: EvalSet,
    q: Sequence[Any],
    t: Sequence[Any],
    failed: Sequence[bool] | None = None,
    time_ms: float = 0.0,
) -> list[Record]:
    """Estimate records of ``method`` on every pair of ``s``, built by the core."""
    out = []
    for i in range(len(s)):
        bad = failed is not None and bool(failed[i])
        out.append(
            _relpose.estimate_record(
                method,
                s.pair(i),
                None if bad else [float(v) for v in q[i]],
                None if bad else [float(v) for v in t[i]],
                time_ms,
            )
        )
    return out


def run_cnn(model: Estimator, s: EvalSet) -> tuple[np.ndarray, np.ndarray, float]:
    """Model estimates for a set (the core's batched encoder and head runs, each image
    encoded once); returns q, t and milliseconds per pair (encode + head)."""
    start = time.perf_counter()
    emb = model.embed_batch(s.images)
    poses = model.estimate_embedded(emb[s.index_a], emb[s.index_b])
    ms = (time.perf_counter() - start) * 1e3 / max(len(s), 1)
    return np.array([p.q for p in poses]), np.array([p.t for p in poses]), ms


def run_classical(
    name: str, s: EvalSet, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ``relpose.baselines`` method at image size ``size`` (images resized, K adjusted)."""
    from relpose.baselines.methods import estimator
    from relpose.baselines.views import resize_view

    est = estimator(name)
    feats = []
    for im, k in zip(s.images, s.k):
        rim, rk = resize_view(im, k, size[0], size[1])
        feats.append((est.detect(rim), rk))
    qs, ts, failed = [], [], []
    for a, b in zip(s.index_a, s.index_b):
        e = est.estimate_features(feats[a][0], feats[b][0], feats[a][1], feats[b][1])
        failed.append(e.failed)
        qs.append(IDENTITY_Q if e.q is None else e.q)
        ts.append(np.array([0.0, 0.0, 1.0]) if e.t is None else e.t)
    return np.array(qs), np.array(ts), np.array(failed)


def evaluate(
    model: Estimator,
    sets: Sequence[EvalSet],
    classical: Sequence[str] = (),
    classical_size: tuple[int, int] = (227, 227),
    blind_t: np.ndarray | None = None,
    log: Callable[[str], None] = print,
) -> tuple[list[Summary], dict[str, dict[str, list[Record]]]]:
    """Summaries (the core's ``MethodSummary``, with ``set``) of the CNN, the image-blind
    baseline and the classical methods on every set, and their records by set and method."""
    summaries: list[Summary] = []
    by_set: dict[str, dict[str, list[Record]]] = {}
    metadata = model.info["metadata"]
    blind_t = blind_t if blind_t is not None else _mean_t(metadata)
    for s in sets:
        groups = by_set.setdefault(s.name, {})
        q, t, ms = run_cnn(model, s)
        cnn = f"cnn:{metadata.get('relpose.arch', '?')}"
        groups[cnn] = _records(cnn, s, q, t, time_ms=ms)
        if blind_t is not None:
            n = len(s)
            groups["image-blind"] = _records(
                "image-blind", s, np.tile(IDENTITY_Q, (n, 1)), np.tile(blind_t, (n, 1))
            )
        for name in classical:
            cq, ct, failed = run_classical(name, s, classical_size)
            method = f"{name}@{classical_size[0]}x{classical_size[1]}"
            groups[method] = _records(method, s, cq, ct, failed)
        for method, records in groups.items():
            summary = _relpose.summarise(records, method, s.name)
            summaries.append(summary)
            extra = f", {ms:.1f} ms/pair" if method == cnn else ""
            log(
                f"{s.name}: {method} ROE {summary['roe']['median_deg']:.2f} "
                f"RTE {summary['rte']['median_deg']:.2f} ({len(s)} pairs, "
                f"{summary['failures']} failed{extra})"
            )
    return summaries, by_set


def markdown_table(summaries: Sequence[Summary]) -> str:
    """Summaries as a Markdown table."""
    lines = [
        "| set | method | pairs | median ROE (deg) | median RTE (deg) | failed |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in summaries:
        lines.append(
            f"| {r['set']} | {r['method']} | {r['pairs']} | {r['roe']['median_deg']:.2f} "
            f"| {r['rte']['median_deg']:.2f} | {r['failures']} |"
        )
    return "\n".join(lines) + "\n"


def write_outputs(
    out: Path, summaries: Sequence[Summary], by_set: dict[str, dict[str, list[Record]]]
) -> None:
    """``summary.json``, ``summary.md``, per-set records and curves under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    _relpose.write_summaries(out / "summary.json", list(summaries))
    (out / "summary.md").write_text(markdown_table(summaries))
    for name, groups in by_set.items():
        file = name.replace(":", "_").replace("/", "_")
        _relpose.write_estimates(
            out / "estimates" / f"{file}.json", [r for rs in groups.values() for r in rs]
        )
        (out / "curves").mkdir(exist_ok=True)
        _relpose.write_curves(
            out / "curves", groups, 90.0, (f"{file}_roe", f"{file}_rte"), title=name
        )


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m relpose.train.evaluate``."""
    p = argparse.ArgumentParser(
        prog="python -m relpose.train.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--model", required=True, help="model folder (encoder.onnx + head.onnx)")
    p.add_argument("--out", default=None, help="folder for summary.json/.md, estimates and cdf.png")
    p.add_argument(
        "--synth-pairs", type=int, default=100, help="held-out synthetic pairs per source (0: none)"
    )
    p.add_argument(
        "--sources", default=None, help="synthetic sources (default: the model's training mix)"
    )
    p.add_argument(
        "--render-size", default=None, help="WxH of the synthetic renders (default: training's)"
    )
    p.add_argument("--textureless-share", type=float, default=0.5)
    p.add_argument(
        "--seed", type=int, default=None, help="training seed (the test seed is derived from it)"
    )
    p.add_argument("--pairs", action="append", default=[], help="pair-list JSON (repeatable)")
    p.add_argument(
        "--scene",
        action="append",
        default=[],
        help="dataset folder, optionally DIR@MIN_OVERLAP (repeatable)",
    )
    p.add_argument(
        "--min-overlap", type=float, default=0.5, help="frustum overlap of --scene pairs without @"
    )
    p.add_argument(
        "--heldout-scene",
        action="append",
        default=[],
        help="like --scene, but only pairs between the views a --real-holdout-every K training left out (repeatable)",
    )
    p.add_argument("--heldout-every", type=int, default=2, help="K of --heldout-scene")
    p.add_argument(
        "--classical", default="orb+5pt,sift+5pt", help="relpose.baselines methods ('' for none)"
    )
    p.add_argument("--classical-size", default="227x227")
    a = p.parse_args(argv)

    model = Estimator(a.model, method="cnn")
    meta = model.info["metadata"]
    train_info = json.loads(meta.get("relpose.train_options", "{}"))
    sources = parse_sources(
        a.sources or train_info.get("sources", "object:dtu49,object:ring,free:random")
    )
    render = (
        tuple(int(v) for v in a.render_size.lower().split("x"))
        if a.render_size
        else (int(train_info.get("render_width", 304)), int(train_info.get("render_height", 228)))
    )
    seed = (a.seed if a.seed is not None else int(train_info.get("seed", 0))) + TEST_SEED_OFFSET
    sets: list[EvalSet] = []
    if a.synth_pairs > 0:
        sets += synth_sets(
            sources,
            seed,
            a.synth_pairs,
            render,
            a.textureless_share,
            int(train_info.get("supersample", 1)),
        )  # type: ignore[arg-type]
    for f in a.pairs:
        path = Path(f)
        sets.append(pair_list_set(path.stem, _relpose.read_pairs(path, images_dir=path.parent)))
    for d, every in [(d, 0) for d in a.scene] + [(d, a.heldout_every) for d in a.heldout_scene]:
        folder, _, overlap = d.partition("@")
        sets.append(scene_set(Path(folder), float(overlap) if overlap else a.min_overlap, every))
    classical = [m for m in a.classical.split(",") if m]
    if classical:
        try:
            import relpose.baselines.methods  # noqa: F401
        except ImportError as e:
            print(f"classical baselines unavailable ({e}); skipping them", file=sys.stderr)
            classical = []
    cw, ch = (int(v) for v in a.classical_size.lower().split("x"))
    summaries, by_set = evaluate(model, sets, classical, (cw, ch))
    table = markdown_table(summaries)
    print(table)
    if a.out:
        write_outputs(Path(a.out), summaries, by_set)
    return 0 if all(math.isfinite(r["roe"]["median_deg"]) for r in summaries) else 1


if __name__ == "__main__":
    sys.exit(main())
