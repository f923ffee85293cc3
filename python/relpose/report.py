"""The paper's comparison as a command: methods on a pair list, curves, a table and raw records.

``python -m relpose.report --pairs PAIRS.json --size 227x227 --methods sift+5pt,orb+5pt
--out DIR`` runs the chosen methods on every pair (or a seeded subsample) at the chosen image
size; ``--dataset DIR`` takes the pairs of a dataset folder by frustum overlap instead, and
``--pairs`` may be given several times to join lists (a mixed set). It writes, under DIR:

- ``pairs.json``: the evaluated pairs (the input of ``relpose eval --pairs`` for the CNN);
- ``estimates/<method>.json``: the records, in the "Estimates" format of docs/FORMATS.md (the
  same as ``relpose eval``), one per pair, failures included;
- ``per_pair.csv``: every method's records, vectors flattened;
- ``summary.md`` / ``summary.json``: median, mean, share under 5/10/20/30 degrees of ROE and
  RTE, failures and time per pair, per method (``summary.json`` in the one schema of
  docs/FORMATS.md "Summary", the core's, as ``relpose eval`` writes it);
- ``roe_curve.{png,svg}``, ``rte_curve.{png,svg}``: cumulative error curves, drawn by the
  core's plotter (the one of ``relpose eval``).

Estimates made elsewhere (``relpose eval`` or ``relpose infer --pairs`` output, e.g. the CNN)
join with ``--estimates FILE``; ``--cnn-model DIR`` runs the CNN in-process instead.
``--core-methods features,two-stage`` adds the core's learned-feature methods
(``relpose.Estimator(method=...)``, as ``relpose eval --method``) at the stored image size
with the pair list's intrinsics (``--size full`` only).
``--hybrid CLASSICAL`` adds the hybrid of a classical method and the CNN (``--cnn-model``, or
the estimates of ``--cnn-estimates``), with its rule fitted on ``--val-pairs`` (and
``--val-cnn-estimates``), never on the test pairs. The ``image-blind`` method (identity rotation
and the mean translation direction of ``--blind-train-pairs``) is always added.
"""

from __future__ import annotations

import argparse
import json
import platform
import random
import sys
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from relpose import _relpose, datasets
from relpose.baselines import (
    METHODS,
    Estimate,
    EvalSize,
    Features,
    PairEstimator,
    load_image,
    resized_intrinsics,
)
from relpose.baselines.blind import image_blind
from relpose.baselines.hybrid import combine, fit_rule
from relpose.baselines.records import (
    FAILURE_DEG,
    Pair,
    pair_key,
    read_estimates,
    read_pairs,
    record,
    to_estimate,
    write_estimates,
    write_estimates_csv,
    write_pairs,
)

__all__ = ["main", "run_core_method", "run_method", "summarise", "write_report"]

CORE_METHODS = ("features", "two-stage")

Record = dict[str, Any]


class _Views:
    """Images of a pair list at the evaluation size, loaded once each, with their K."""

    def __init__(self, size: EvalSize) -> None:
        self.size = size
        self._images: dict[str, np.ndarray] = {}

    def get(self, pair: Pair, side: str) -> tuple[str, np.ndarray, np.ndarray]:
        path = pair.get(f"image_{side}")
        if path is None:
            raise ValueError(
                f"pair {pair.get('id_a')}-{pair.get('id_b')} has no image_{side}; image methods need images"
            )
        image = self._images.get(path)
        if image is None:
            image = load_image(path)
            self._images[path] = image
        k = np.asarray(pair[f"k_{side}"], dtype=np.float64).reshape(3, 3)
        stored = (int(pair[f"size_{side}"][0]), int(pair[f"size_{side}"][1]))
        h, w = image.shape[:2]
        if stored != (w, h):  # the pair's K is for another size of this image
            k = resized_intrinsics(k, stored, (w, h))
        image, k = self.size.apply(image, k)
        return path, image, k


def run_method(
    name: str, pairs: Sequence[Pair], size: EvalSize, progress: bool = True
) -> list[Record]:
    """Records of a feature-based method on every pair (features computed once per image)."""
    method = PairEstimator(name)
    views = _Views(size)
    features: dict[str, tuple[Features, np.ndarray]] = {}
    out = []
    start = time.perf_counter()

    def feats(pair: Pair, side: str) -> tuple[Features, np.ndarray]:
        path, image, k = views.get(pair, side)
        key = f"{path}|{k.tobytes().hex()}"
        if key not in features:
            features[key] = (method.detect(image), k)
        return features[key]

    for i, pair in enumerate(pairs):
        fa, k_a = feats(pair, "a")
        fb, k_b = feats(pair, "b")
        out.append(record(name, pair, method.estimate_features(fa, fb, k_a, k_b)))
        if progress and (i + 1) % 50 == 0:
            print(
                f"  {name}: {i + 1}/{len(pairs)} pairs, {time.perf_counter() - start:.0f} s",
                file=sys.stderr,
            )
    return out


def run_cnn(model: Path | None, pairs: Sequence[Pair]) -> list[Record]:
    """Records of the CNN (``relpose._relpose.Estimator``; None: the embedded default model) on
    every pair, each image encoded once; ``time_ms`` is the run's wall time over the pairs."""
    from relpose._relpose import Estimator

    name = "cnn:default" if model is None else f"cnn:{model.resolve().name}"
    estimator = Estimator(None if model is None else str(model), method="cnn")
    start = time.perf_counter()
    found = estimator.estimate_batch([(p["image_a"], p["image_b"]) for p in pairs], keep_going=True)
    per_pair = (time.perf_counter() - start) * 1e3 / max(len(pairs), 1)
    out = []
    for pair, pose in zip(pairs, found, strict=True):
        est = (
            Estimate.failure(per_pair)
            if pose is None
            else Estimate(np.asarray(pose.q), np.asarray(pose.t), None, False, per_pair)
        )
        out.append(record(name, pair, est))
    return out


def run_core_method(method: str, model: Path | None, pairs: Sequence[Pair]) -> list[Record]:
    """Records of the core's ``features`` or ``two-stage`` method (``relpose._relpose.Estimator
    (method=...).estimate_pairs``: XFeat once per image, the CNN's Siamese cache) on every pair
    at the stored image size with the pair list's K; failures (an unreadable image) are failed
    records. ``model``: the CNN of ``two-stage`` (None: the embedded default)."""
    from relpose._relpose import Estimator

    if method not in CORE_METHODS:
        raise ValueError(
            f"unknown core method {method!r}; expected one of {', '.join(CORE_METHODS)}"
        )
    estimator = Estimator(None if model is None else str(model), method=method)
    return estimator.estimate_pairs(list(pairs), keep_going=True)


def _matched(records: Sequence[Record], pairs: Sequence[Pair], source: str) -> list[Record]:
    """The records of ``source`` in the order of ``pairs``; every pair must have one."""
    keys = [pair_key(p) for p in pairs]
    if len(set(keys)) != len(keys):
        raise ValueError(
            "the pair list has pairs that share view ids and image names; estimates cannot be matched to them"
        )
    by_key = {pair_key(r): r for r in records}
    missing = [pair_key(p) for p in pairs if pair_key(p) not in by_key]
    if missing:
        raise ValueError(
            f"{source} has no estimate for {len(missing)} of {len(pairs)} pairs, e.g. {missing[0]}"
        )
    return [by_key[pair_key(p)] for p in pairs]


def _methods_in(records: Sequence[Record]) -> dict[str, list[Record]]:
    grouped: dict[str, list[Record]] = {}
    for r in records:
        grouped.setdefault(r["method"], []).append(r)
    return grouped


def _rescored(records: Sequence[Record], pairs: Sequence[Pair]) -> list[Record]:
    """Records from elsewhere, errors recomputed against this pair list (failures as 180)."""
    return [record(r["method"], p, to_estimate(r)) for r, p in zip(records, pairs, strict=True)]


def _errors(records: Sequence[Record], key: str) -> list[float]:
    return [FAILURE_DEG if r["failed"] or r[key] is None else float(r[key]) for r in records]


def summarise(records: Sequence[Record]) -> dict[str, Any]:
    """Summary of one method's records (failures count as 180 degrees): the core's
    ``MethodSummary`` (docs/FORMATS.md "Summary"), the entry ``relpose eval`` writes."""
    return _relpose.summarise(list(records))


def _share(s: dict[str, float], threshold: int) -> float:
    return float(s[f"under_{threshold}"])


def _markdown(summaries: Sequence[dict[str, Any]], title: str, notes: Sequence[str]) -> str:
    head = (
        "| method | pairs | failures | ROE median | ROE mean | ROE <=5 | <=10 | <=20 | <=30 "
        "| RTE median | RTE mean | RTE <=5 | <=10 | <=20 | <=30 | ms/pair |"
    )
    lines = [f"### {title}", "", head, "|" + "---|" * 16]
    for s in summaries:
        cells = [s["method"], str(s["pairs"]), str(s["failures"])]
        for key in ("roe", "rte"):
            m = s[key]
            cells += [f"{m['median_deg']:.2f}", f"{m['mean_deg']:.2f}"] + [
                f"{100 * _share(m, t):.0f}%" for t in (5, 10, 20, 30)
            ]
        cells.append(f"{s['time_ms_mean']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines += [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def _file_name(method: str) -> str:
    return method.replace(":", "_").replace("/", "_")


def write_report(
    out: Path, groups: dict[str, list[Record]], title: str, notes: Sequence[str]
) -> str:
    """Writes estimates, CSV, summary and curves of every method under ``out``; returns the table."""
    out.mkdir(parents=True, exist_ok=True)
    for name, records in groups.items():
        write_estimates(out / "estimates" / f"{_file_name(name)}.json", records)
    write_estimates_csv(out / "per_pair.csv", [r for records in groups.values() for r in records])
    summaries = [summarise(records) for records in groups.values()]
    table = _markdown(summaries, title, notes)
    (out / "summary.md").write_text(table)
    _relpose.write_summaries(out / "summary.json", summaries)
    _relpose.write_curves(out, groups, 180.0, ("roe_curve", "rte_curve"), title)
    return table


def _subsample(pairs: list[Pair], max_pairs: int | None, seed: int) -> list[Pair]:
    if max_pairs is None or len(pairs) <= max_pairs:
        return pairs
    keep = sorted(random.Random(seed).sample(range(len(pairs)), max_pairs))
    return [pairs[i] for i in keep]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m relpose.report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--pairs",
        type=Path,
        action="append",
        help="pair list (JSON, `relpose pairs` output); repeatable: the lists are joined",
    )
    src.add_argument(
        "--dataset",
        type=Path,
        help="dataset folder (any format `relpose.datasets.load` reads); pairs by frustum overlap",
    )
    p.add_argument(
        "--min-overlap",
        type=float,
        help="with --dataset: minimum frustum overlap (default: the core's)",
    )
    p.add_argument(
        "--near",
        type=float,
        help="with --dataset: near depth of the frusta (with --far; default: the dataset's)",
    )
    p.add_argument("--far", type=float, help="with --dataset: far depth of the frusta")
    p.add_argument(
        "--heldout-every",
        type=int,
        default=0,
        help="with --dataset: only pairs between every K-th view, the views a `python -m relpose.train --real-holdout-every K` run left out",
    )
    p.add_argument(
        "--size",
        default="227x227",
        help="evaluation image size: WxH (squash, as the paper) or 'full'",
    )
    p.add_argument(
        "--methods",
        default="orb+5pt,sift+5pt",
        help=f"comma-separated feature methods, from: {', '.join(METHODS)}",
    )
    p.add_argument(
        "--core-methods",
        default="",
        help=f"comma-separated methods of the core, from: {', '.join(CORE_METHODS)}; run in-process at the stored image "
        "size with the pair list's K (needs --size full; the CNN of two-stage is --cnn-model, default the embedded one)",
    )
    p.add_argument(
        "--estimates",
        type=Path,
        action="append",
        default=[],
        help="estimates file or folder of them to overlay (`relpose eval` output, or a previous report's estimates/ at the "
        "same size; a method found there is not rerun); repeatable, joined",
    )
    p.add_argument(
        "--blind-train-pairs",
        type=Path,
        help="pair list whose mean translation is the image-blind prior (default: for each pair, the other pairs of its scene)",
    )
    p.add_argument(
        "--hybrid",
        help="classical method(s), comma-separated, each combined with the CNN into a hybrid (`hybrid`, or `hybrid:<method>` "
        "for several); needs --val-pairs and --cnn-model or --cnn-estimates + --val-cnn-estimates",
    )
    p.add_argument(
        "--cnn-estimates",
        type=Path,
        action="append",
        default=[],
        help="CNN estimates on --pairs (`relpose eval` output); repeatable, joined",
    )
    p.add_argument(
        "--cnn-model",
        help="run the CNN in-process on --pairs (and --val-pairs): a model folder, or 'default' for the embedded model; "
        "instead of --cnn-estimates / --val-cnn-estimates",
    )
    p.add_argument("--val-pairs", type=Path, help="validation pair list for the hybrid's rule")
    p.add_argument(
        "--val-cnn-estimates",
        type=Path,
        action="append",
        default=[],
        help="CNN estimates on --val-pairs; repeatable, joined",
    )
    p.add_argument(
        "--val-estimates",
        type=Path,
        action="append",
        default=[],
        help="estimates files or folders holding the classical method on --val-pairs (default: run it)",
    )
    p.add_argument(
        "--max-pairs", type=int, help="evaluate a seeded random subsample of this many pairs"
    )
    p.add_argument("--max-val-pairs", type=int, help="subsample the validation pairs likewise")
    p.add_argument("--seed", type=int, default=0, help="subsampling seed")
    p.add_argument(
        "--by-scene",
        action="store_true",
        help="also a table and curves per scene of the pair list (e.g. synth-textured / synth-textureless)",
    )
    p.add_argument(
        "--title", help="figure and table title (default: the pair list's name and the size)"
    )
    p.add_argument("--out", required=True, type=Path, help="output folder")
    return p


def _blind_records(pairs: Sequence[Pair], train: Sequence[Pair] | None) -> list[Record]:
    if train is not None:
        est = image_blind(train)
        return [record("image-blind", p, est) for p in pairs]
    # Leave-one-out within the scene: each pair's prior is the mean direction of the scene's other pairs.
    out = []
    for i, p in enumerate(pairs):
        others = [o for j, o in enumerate(pairs) if j != i and o.get("scene") == p.get("scene")]
        out.append(record("image-blind", p, image_blind(others)))
    return out


def _computed_here(method: str) -> bool:
    return method in ("hybrid", "image-blind") or method.startswith("hybrid:")


def _read_all(paths: Sequence[Path]) -> tuple[list[Record], dict[str, list[str]]]:
    """Records of every estimates file in ``paths`` (a folder stands for its ``*.json``), and
    the files each method came from."""
    records: list[Record] = []
    files: dict[str, list[str]] = {}
    for path in paths:
        for f in sorted(path.glob("*.json")) if path.is_dir() else [path]:
            found = read_estimates(f)
            records += found
            for name in {r["method"] for r in found}:
                files.setdefault(name, []).append(str(f))
    return records, files


def _loaded(
    paths: Sequence[Path], pairs: Sequence[Pair], notes: list[str], wanted: Sequence[str]
) -> dict[str, list[Record]]:
    """The methods in the estimates ``paths``: those in ``wanted`` must cover every pair; the
    others join only where they do (e.g. a CNN file), and are skipped with a note otherwise."""
    records, files = _read_all(paths)
    out = {}
    for name, group in _methods_in(records).items():
        if _computed_here(name):
            continue  # always made afresh from this run's inputs
        source = f"the {name} estimates in {', '.join(files[name])}"
        try:
            matched = _matched(group, pairs, source)
        except ValueError:
            if name in wanted:
                raise
            notes.append(f"{name}: in the estimates files but not for every pair; left out.")
            continue
        out[name] = _rescored(matched, pairs)
        notes.append(f"{name}: estimates read from {', '.join(f'`{f}`' for f in files[name])}.")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the report; returns the exit status."""
    args = _parser().parse_args(argv)
    size = EvalSize(args.size)
    if args.dataset is not None:
        scene = datasets.load(
            args.dataset.resolve()
        )  # absolute image paths in the written pairs.json
        kwargs: dict[str, Any] = {"near": args.near, "far": args.far}
        if args.min_overlap is not None:
            kwargs["min_overlap"] = args.min_overlap
        all_pairs: list[Pair] = scene.pairs(**kwargs)
        source = f"{args.dataset} (frustum overlap >= {args.min_overlap if args.min_overlap is not None else datasets.DEFAULT_MIN_OVERLAP})"
        name = scene.name
        if args.heldout_every:
            all_pairs = datasets.view_split(all_pairs, args.heldout_every, held_out=True)
            source += f", only pairs between held-out views (every {args.heldout_every}-th from the first)"
    else:
        all_pairs = [p for path in args.pairs for p in read_pairs(path)]
        source = ", ".join(str(p) for p in args.pairs)
        name = "+".join(p.parent.name if p.stem == "pairs" else p.stem for p in args.pairs)
    if not all_pairs:
        raise SystemExit(f"no pairs in {source}")
    no_truth = [p for p in all_pairs if p.get("q") is None or p.get("t") is None]
    if no_truth:
        raise SystemExit(
            f"the report needs ground truth; {len(no_truth)} pairs of {source} have no q/t, e.g. {pair_key(no_truth[0])}"
        )
    pairs = _subsample(all_pairs, args.max_pairs, args.seed)
    write_pairs(
        args.out / "pairs.json", pairs
    )  # the evaluated pairs, e.g. for `relpose eval --pairs`
    title = args.title or f"{name} at {size}"
    notes = [
        f"{len(pairs)} of {len(all_pairs)} pairs from `{source}`"
        + (f" (seeded subsample, seed {args.seed})" if args.max_pairs else "")
        + f", images at {size}.",
        "Failures count as 180 degrees in every column; time per pair is wall time on one pair from scratch (both images' features, matching, solving).",
        f"Made {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC on {platform.machine()} ({platform.processor() or 'cpu'}), "
        f"command: `python -m relpose.report {' '.join(sys.argv[1:] if argv is None else argv)}`",
    ]
    methods = [m for m in args.methods.split(",") if m]
    hybrids = [m for m in (args.hybrid or "").split(",") if m]
    methods += [h for h in hybrids if h not in methods]
    loaded = _loaded(args.estimates, pairs, notes, methods)
    if args.cnn_estimates:
        loaded.update(_loaded(args.cnn_estimates, pairs, notes, ["*"]))
    cnn_run: list[Record] | None = None
    if args.cnn_model is not None:
        if args.cnn_estimates or args.val_cnn_estimates:
            raise SystemExit("give --cnn-model or --cnn-estimates/--val-cnn-estimates, not both")
        print(f"running the CNN ({args.cnn_model}) on {len(pairs)} pairs", file=sys.stderr)
        cnn_run = run_cnn(_model_dir(args.cnn_model), pairs)
        loaded[cnn_run[0]["method"]] = cnn_run
    groups: dict[str, list[Record]] = {}
    for name in methods:
        if name in loaded:
            groups[name] = loaded.pop(name)
            continue
        print(f"running {name} on {len(pairs)} pairs at {size}", file=sys.stderr)
        groups[name] = run_method(name, pairs, size)
    core = [m for m in args.core_methods.split(",") if m]
    unknown = [m for m in core if m not in CORE_METHODS]
    if unknown:
        raise SystemExit(
            f"--core-methods: unknown {', '.join(unknown)}; expected {', '.join(CORE_METHODS)}"
        )
    if core and size.size is not None:
        raise SystemExit("--core-methods run at the stored image size: use --size full")
    for method in core:
        print(f"running the core's {method} on {len(pairs)} pairs", file=sys.stderr)
        found = run_core_method(method, _model_dir(args.cnn_model or "default"), pairs)
        groups[found[0]["method"]] = found
        notes.append(
            f'{found[0]["method"]}: `relpose.Estimator(method="{method}").estimate_pairs` at the stored '
            "size with the pair list's K; time per pair is the run's wall time over the pairs (features once per image)."
        )
    groups.update(loaded)
    if hybrids:
        val_pairs, cnn_val = _validation(args, pairs, cnn_run)
        for classical in hybrids:
            name = "hybrid" if len(hybrids) == 1 else f"hybrid:{classical}"
            groups[name], rule_note = _hybrid(
                args, name, classical, pairs, size, groups[classical], cnn_run, val_pairs, cnn_val
            )
            notes.append(rule_note)
    train = read_pairs(args.blind_train_pairs) if args.blind_train_pairs else None
    groups["image-blind"] = _blind_records(pairs, train)
    notes.append(
        f"image-blind: identity rotation and the mean translation direction of `{args.blind_train_pairs}`."
        if train is not None
        else "image-blind: identity rotation and, for each pair, the mean translation direction of the other pairs of its scene (leave-one-out)."
    )
    table = write_report(args.out, groups, title, notes)
    if args.by_scene:
        for scene_name in sorted({str(p.get("scene")) for p in pairs}):
            keep = [i for i, p in enumerate(pairs) if str(p.get("scene")) == scene_name]
            sub = {name: [records[i] for i in keep] for name, records in groups.items()}
            part = write_report(
                args.out / f"scene_{scene_name}",
                sub,
                f"{title}, {scene_name}",
                [f"{len(keep)} pairs of scene {scene_name}; see the parent folder for the notes."],
            )
            table += "\n" + part
        (args.out / "summary.md").write_text(table)
    print(table)
    return 0


def _model_dir(spec: str) -> Path | None:
    return None if spec == "default" else Path(spec)


def _validation(
    args: argparse.Namespace, pairs: Sequence[Pair], cnn_run: list[Record] | None
) -> tuple[list[Pair], list[Record]]:
    """The validation pairs (disjoint from the test pairs) and the CNN's records on them."""
    if not (
        args.val_pairs and (cnn_run is not None or (args.cnn_estimates and args.val_cnn_estimates))
    ):
        raise SystemExit(
            "--hybrid needs --val-pairs and either --cnn-model or --cnn-estimates and --val-cnn-estimates"
        )
    val_pairs = _subsample(read_pairs(args.val_pairs), args.max_val_pairs, args.seed)
    test_keys = {pair_key(p) for p in pairs}
    shared = [pair_key(p) for p in val_pairs if pair_key(p) in test_keys]
    if shared:
        raise SystemExit(
            f"the validation pairs must not include test pairs; {len(shared)} do, e.g. {shared[0]}"
        )
    if cnn_run is not None:
        cnn_val = run_cnn(_model_dir(args.cnn_model), val_pairs)
        write_estimates(
            args.out / "validation" / f"{_file_name(cnn_val[0]['method'])}.json", cnn_val
        )
    else:
        cnn_val = _rescored(
            _matched(_single_method(args.val_cnn_estimates), val_pairs, "--val-cnn-estimates"),
            val_pairs,
        )
    return val_pairs, cnn_val


def _hybrid(
    args: argparse.Namespace,
    name: str,
    hybrid: str,
    pairs: Sequence[Pair],
    size: EvalSize,
    classical: Sequence[Record],
    cnn_run: list[Record] | None,
    val_pairs: Sequence[Pair],
    cnn_val: Sequence[Record],
) -> tuple[list[Record], str]:
    """The hybrid of the classical method ``hybrid`` and the CNN, its rule fitted on validation."""
    if args.val_estimates:
        found = _methods_in(_read_all(args.val_estimates)[0]).get(hybrid)
        if found is None:
            raise SystemExit(f"--val-estimates hold no {hybrid} estimates")
        classical_val = _rescored(_matched(found, val_pairs, "--val-estimates"), val_pairs)
    else:
        print(f"running {hybrid} on {len(val_pairs)} validation pairs at {size}", file=sys.stderr)
        classical_val = run_method(hybrid, val_pairs, size)
    write_estimates(args.out / "validation" / f"{_file_name(hybrid)}.json", classical_val)
    fit = fit_rule(
        [to_estimate(r) for r in classical_val],
        [to_estimate(r) for r in cnn_val],
        _errors(classical_val, "roe_deg"),
        _errors(cnn_val, "roe_deg"),
    )
    cnn_test = (
        cnn_run
        if cnn_run is not None
        else _matched(_single_method(args.cnn_estimates), pairs, "--cnn-estimates")
    )
    cnn_name = cnn_test[0]["method"]
    out = [
        record(name, p, combine(fit.rule, to_estimate(c), to_estimate(m)))
        for p, c, m in zip(pairs, classical, cnn_test, strict=True)
    ]
    note = (
        f"{name} = {hybrid} + {cnn_name}; rule fitted on {len(val_pairs)} validation pairs from `{args.val_pairs}` "
        f"(share of ROE <= 10 deg there {100 * fit.share_under_10:.0f}%, median {fit.median_roe_deg:.2f} deg): {fit.rule}."
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (
        args.out
        / ("hybrid_rule.json" if name == "hybrid" else f"hybrid_rule_{_file_name(hybrid)}.json")
    ).write_text(
        json.dumps(
            {
                "classical": hybrid,
                "cnn": cnn_name,
                "validation_pairs": str(args.val_pairs),
                "validation_share_under_10": fit.share_under_10,
                "validation_median_roe_deg": fit.median_roe_deg,
                "chosen": {
                    "min_inliers": fit.rule.min_inliers,
                    "max_disagreement_deg": fit.rule.max_disagreement_deg,
                },
                "tried": fit.table,
            },
            indent=1,
        )
        + "\n"
    )
    return out, note


def _single_method(paths: Sequence[Path]) -> list[Record]:
    groups = _methods_in(_read_all(paths)[0])
    if len(groups) != 1:
        raise SystemExit(
            f"{', '.join(map(str, paths))} should hold one method's estimates, they hold {', '.join(groups) or 'none'}"
        )
    return next(iter(groups.values()))


if __name__ == "__main__":
    raise SystemExit(main())
