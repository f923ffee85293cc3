"""Accuracy of an exported model: ``python -m relpose.train.evaluate --model models/default``.

Runs the model folder exactly as shipped (onnxruntime, the core's preprocessing) and reports
median ROE/RTE (degrees) per evaluation set, beside the image-blind baseline (identity rotation
+ the mean translation direction of the training pairs, stored in the model metadata) and, when
``relpose.baselines`` is installed, OpenCV ORB and SIFT + five-point RANSAC at the same image
size. Sets:

* ``synth-<family>:<rig>-textured`` / ``-textureless``: held-out synthetic scenes (a seed that
  neither training nor validation used);
* every ``--pairs FILE`` (a pair list of docs/FORMATS.md, e.g. from ``relpose pairs``) and
  every ``--scene DIR`` (a dataset folder the core reads, paired by frustum overlap).

Writes ``summary.json``, ``summary.md``, per-set estimate records and ``cdf.png`` to ``--out``.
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
from relpose.train.data import InputSpec, SynthSource, parse_sources, render_synth
from relpose.train.losses import pose_errors_deg

TEST_SEED_OFFSET = 2_000_003
IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


class OnnxModel:
    """A model folder (docs/FORMATS.md) run with onnxruntime; encodes each image once."""

    def __init__(self, model_dir: str | Path) -> None:
        import onnx
        import onnxruntime as ort

        self.dir = Path(model_dir)
        meta = onnx.load(str(self.dir / "encoder.onnx"), load_external_data=False).metadata_props
        self.metadata = {p.key: p.value for p in meta}
        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        self.encoder = ort.InferenceSession(
            str(self.dir / "encoder.onnx"), opts, providers=["CPUExecutionProvider"]
        )
        self.head = ort.InferenceSession(
            str(self.dir / "head.onnx"), opts, providers=["CPUExecutionProvider"]
        )
        size = self.metadata.get("relpose.input_size", "227x227")
        w, h = (int(v) for v in size.split("x"))
        shorter = self.metadata.get("relpose.resize_shorter")
        self.spec = InputSpec(
            w,
            h,
            self.metadata.get("relpose.resize", "squash"),
            int(shorter) if shorter else None,
            tuple(float(v) for v in self.metadata["relpose.mean"].split(",")),  # type: ignore[arg-type]
            tuple(float(v) for v in self.metadata["relpose.std"].split(",")),  # type: ignore[arg-type]
        )

    @property
    def train_mean_t(self) -> np.ndarray | None:
        """The mean translation direction of the training pairs (image-blind baseline)."""
        v = self.metadata.get("relpose.train_mean_t")
        return np.array([float(x) for x in v.split(",")]) if v else None

    def encode(self, images: Sequence[np.ndarray], batch: int = 16) -> np.ndarray:
        """Embeddings of HxWx3 uint8 images."""
        out = []
        for i in range(0, len(images), batch):
            x = np.stack([self.spec.prepare(im) for im in images[i : i + batch]])
            out.append(self.encoder.run(None, {"image": x})[0])
        return np.concatenate(out)

    def pair(self, ea: np.ndarray, eb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw (q, t) for embeddings of the first and second images."""
        q, t = self.head.run(None, {"embedding_a": ea, "embedding_b": eb})
        return q, t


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

    def __len__(self) -> int:
        return len(self.index_a)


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
    return EvalSet(name, images, ia, ib, q, t, ks)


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


@dataclass
class Row:
    """Summary of one method on one set."""

    set: str
    method: str
    pairs: int
    roe_med: float
    rte_med: float
    failed: int = 0
    roe: list[float] = field(default_factory=list, repr=False)
    rte: list[float] = field(default_factory=list, repr=False)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {k: v for k, v in self.__dict__.items() if k not in ("roe", "rte")}


def _row(
    set_name: str,
    method: str,
    q: np.ndarray,
    t: np.ndarray,
    s: EvalSet,
    failed: np.ndarray | None = None,
) -> Row:
    roe, rte = pose_errors_deg(q, t, s.q, s.t)
    if failed is not None:
        roe = np.where(failed, 180.0, roe)
        rte = np.where(failed, 180.0, rte)
    return Row(
        set_name,
        method,
        len(s),
        float(np.median(roe)),
        float(np.median(rte)),
        int(failed.sum()) if failed is not None else 0,
        roe.tolist(),
        rte.tolist(),
    )


def run_cnn(model: OnnxModel, s: EvalSet) -> tuple[np.ndarray, np.ndarray, float]:
    """Model estimates for a set; returns q, t and milliseconds per pair (encode + head)."""
    start = time.perf_counter()
    emb = model.encode(s.images)
    q, t = model.pair(emb[s.index_a], emb[s.index_b])
    ms = (time.perf_counter() - start) * 1e3 / max(len(s), 1)
    return q, t, ms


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
    model: OnnxModel,
    sets: Sequence[EvalSet],
    classical: Sequence[str] = (),
    classical_size: tuple[int, int] = (227, 227),
    blind_t: np.ndarray | None = None,
    log: Callable[[str], None] = print,
) -> list[Row]:
    """Rows for the CNN, the image-blind baseline and the classical methods on every set."""
    rows = []
    blind_t = blind_t if blind_t is not None else model.train_mean_t
    for s in sets:
        q, t, ms = run_cnn(model, s)
        r = _row(s.name, f"cnn:{model.metadata.get('relpose.arch', '?')}", q, t, s)
        rows.append(r)
        log(
            f"{s.name}: {r.method} ROE {r.roe_med:.2f} RTE {r.rte_med:.2f} ({len(s)} pairs, {ms:.1f} ms/pair)"
        )
        if blind_t is not None:
            n = len(s)
            rb = _row(
                s.name, "image-blind", np.tile(IDENTITY_Q, (n, 1)), np.tile(blind_t, (n, 1)), s
            )
            rows.append(rb)
            log(f"{s.name}: image-blind ROE {rb.roe_med:.2f} RTE {rb.rte_med:.2f}")
        for name in classical:
            cq, ct, failed = run_classical(name, s, classical_size)
            rc = _row(s.name, f"{name}@{classical_size[0]}x{classical_size[1]}", cq, ct, s, failed)
            rows.append(rc)
            log(
                f"{s.name}: {rc.method} ROE {rc.roe_med:.2f} RTE {rc.rte_med:.2f} ({rc.failed} failed)"
            )
    return rows


def markdown_table(rows: Sequence[Row]) -> str:
    """Rows as a Markdown table."""
    lines = [
        "| set | method | pairs | median ROE (deg) | median RTE (deg) | failed |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r.set} | {r.method} | {r.pairs} | {r.roe_med:.2f} | {r.rte_med:.2f} | {r.failed} |"
        )
    return "\n".join(lines) + "\n"


def plot_cdf(rows: Sequence[Row], path: Path) -> None:
    """Cumulative error curves (share of pairs under an error) per set and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r.set for r in rows))
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 3 * len(names)), squeeze=False)
    for i, name in enumerate(names):
        for r in rows:
            if r.set != name:
                continue
            for j, errs in enumerate((r.roe, r.rte)):
                e = np.sort(np.asarray(errs))
                axes[i][j].plot(e, np.arange(1, len(e) + 1) / len(e), label=r.method)
        for j, what in enumerate(("ROE", "RTE")):
            axes[i][j].set_xlim(0, 90)
            axes[i][j].set_ylim(0, 1)
            axes[i][j].set_title(f"{name}: {what}", fontsize=9)
            axes[i][j].set_xlabel("error (deg)")
        axes[i][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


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

    model = OnnxModel(a.model)
    meta = model.metadata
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
    rows = evaluate(model, sets, classical, (cw, ch))
    table = markdown_table(rows)
    print(table)
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps([r.summary() for r in rows], indent=2))
        (out / "summary.md").write_text(table)
        (out / "errors.json").write_text(
            json.dumps([{**r.summary(), "roe": r.roe, "rte": r.rte} for r in rows])
        )
        plot_cdf(rows, out / "cdf.png")
    return 0 if all(math.isfinite(r.roe_med) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
