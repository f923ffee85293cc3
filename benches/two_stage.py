"""cnn, features and two-stage (``relpose infer --method``) against sift+poselib and
xfeat-lg+poselib on the real sets of ../shared/data at their stored size.

    .venv/bin/python benches/two_stage.py --out runs/two_stage            # every set
    .venv/bin/python benches/two_stage.py --sets dtu24 --max-pairs 40 --out runs/quick
    .venv/bin/python benches/two_stage.py --no-intrinsics --methods cnn,features,two-stage \
        --sets val-free,val-forward,val-dtu49,val-handheld,val-ring --out runs/val_no_k

``--no-intrinsics`` drops K from the pair lists: the no-intrinsics rule (the focal lengths the
matches support, chosen by the CNN) was chosen on the ``val-*`` scans (rendered by the script,
one per synthetic rig, seeds no training or test uses), then reported on the real sets.

For each set: the pair list (``relpose pairs``, evenly subsampled to ``--max-pairs``), then
each relpose method through the release CLI (features cached per image within the run) and
each baseline through ``relpose.baselines`` (features cached per image too); each method's
estimate records go to ``OUT/SET/METHOD.json``. Writes ``OUT/summary.json``, the core's
summaries (docs/FORMATS.md "Summary", one per set and method, ``set`` naming the set), and
``OUT/summary.md``, a table of them: pairs, share with ROE at or under 10 degrees, median
ROE / RTE, milliseconds per pair (the mean ``time_ms``: the run's wall time over its pairs,
excluding model loading for the CLI methods; for the baselines the sum of per-image
extraction and per-pair matching + solving over the pairs) and, for the methods whose
records say where the pose came from (features, two-stage), the share from matches.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from relpose import _relpose

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")
CLI = REPO / "target" / "release" / "relpose"

#: rig and seed of each validation scan (no training or test seed)
VAL_SCANS: dict[str, tuple[str, int]] = {
    "val-free": ("free", 201),
    "val-forward": ("forward", 202),
    "val-dtu49": ("dtu49", 101),
    "val-handheld": ("handheld", 203),
    "val-ring": ("ring", 204),
}
#: the same rigs rendered without texture (shading only): with the val-* scans, the validation
#: data of the decision's LighterGlue score test (--min-match-score)
VAL_FLAT_SCANS: dict[str, tuple[str, int]] = {
    "valflat-dtu49": ("dtu49", 301),
    "valflat-free": ("free", 302),
    "valflat-ring": ("ring", 303),
    "valflat-forward": ("forward", 304),
    "valflat-handheld": ("handheld", 305),
}
#: name -> (source given to `relpose pairs`, --min-overlap); "synth-textureless" is a
#: synthetic textureless scan rendered by the script (seed 103; the validation scans of
#: two_stage_validation.py use seeds 101 and 102).
SETS: dict[str, tuple[str, float]] = {
    "dtu24": ("dtu_scan24_384/scan24_par.txt", 0.5),
    "synth-textureless": ("", 0.5),
    # validation scans of the no-intrinsics rule (--no-intrinsics): one per synthetic rig
    **{name: ("", 0.3) for name in VAL_SCANS},
    **{name: ("", 0.3) for name in VAL_FLAT_SCANS},
    "fountain": ("strecha/fountain-P11", 0.0),
    "castle": ("strecha/castle-P30", 0.0),
    "dino": ("dino_sparse_ring/dinoSR_par.txt", 0.0),
}
CLI_METHODS = ("cnn", "features", "two-stage")
BASELINES = ("sift+poselib", "xfeat-lg+poselib")


def pair_list(name: str, out: Path, max_pairs: int, no_k: bool = False) -> Path:
    source, overlap = SETS[name]
    out.mkdir(parents=True, exist_ok=True)
    every = out / "all_pairs.json"
    if not source:
        # rendered: the textureless scan, or a validation scan of one rig (textured)
        rig, seed = {**VAL_SCANS, **VAL_FLAT_SCANS}.get(name, ("dtu49", 103))
        scan = out / "scan"
        if not scan.is_dir():
            synth = [str(CLI), "synth", "--out", str(scan), "--rig", rig, "--size", "640x480"]
            synth += ["--seed", str(seed), "--noise"]
            if name == "synth-textureless" or name in VAL_FLAT_SCANS:
                synth.append("--textureless")
            subprocess.run(synth, check=True, capture_output=True)
        cmd = [str(CLI), "pairs", "--dtu", str(scan / "Rectified" / "scan1")]
    else:
        cmd = [str(CLI), "pairs", str(SHARED / source)]
    cmd += ["--min-overlap", str(overlap)]
    subprocess.run([*cmd, "--out", str(every)], check=True, capture_output=True)
    pairs = _relpose.read_pairs(every)
    if name == "dtu24":
        # only pairs between the 25 views the shipped CNN never saw (models/MODEL_CARD.md:
        # DTU positions 1, 3, ..., 49 = images 000000, 000002, ...)
        pairs = [
            p for p in pairs if all(int(Path(p[k]).stem) % 2 == 0 for k in ("image_a", "image_b"))
        ]
    if len(pairs) > max_pairs:
        keep = np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int)
        pairs = [pairs[i] for i in keep]
    if no_k:
        for p in pairs:
            p.pop("k_a", None)
            p.pop("k_b", None)
    path = out / ("pairs_no_k.json" if no_k else "pairs.json")
    _relpose.write_pairs(path, pairs)
    return path


def run_cli(
    method: str, pairs: Path, out: Path, threads: int, extra: list[str]
) -> list[dict[str, Any]]:
    path = out / f"{method}.json"
    cmd = [str(CLI), "infer", "--pairs", str(pairs), "--method", method, "--no-exif", *extra]
    cmd += ["--threads", str(threads), "--out", str(path)]
    subprocess.run(cmd, check=True, capture_output=True)
    return _relpose.read_estimates(path)


def run_baseline(method: str, pairs: Path, out: Path) -> list[dict[str, Any]]:
    from relpose.baselines.methods import estimator
    from relpose.baselines.records import read_pairs, record
    from relpose.baselines.views import load_image

    est = estimator(method)
    features: dict[str, Any] = {}
    records = []
    for pair in read_pairs(pairs):
        for key in ("image_a", "image_b"):
            image = str(pair[key])
            if image not in features:
                features[image] = est.detect(load_image(image))
        fa, fb = features[str(pair["image_a"])], features[str(pair["image_b"])]
        e = est.estimate_features(fa, fb, np.asarray(pair["k_a"]), np.asarray(pair["k_b"]))
        records.append(record(method, pair, e))
    # time per pair: each image's extraction once, plus the pair's own matching and solving
    extraction = sum(f.time_ms for f in features.values())
    for r, pair in zip(records, read_pairs(pairs), strict=True):
        fa, fb = features[str(pair["image_a"])], features[str(pair["image_b"])]
        r["time_ms"] = r["time_ms"] - fa.time_ms - fb.time_ms + extraction / len(records)
    _relpose.write_estimates(out / f"{method}.json", records)
    return records


def from_matches(records: list[dict[str, Any]]) -> float | None:
    """The share of records whose pose came from matches; None when the records do not say
    (methods other than features and two-stage)."""
    sources = [r.get("source") for r in records]
    return float(np.mean([x == "matches" for x in sources])) if any(sources) else None


def table_row(name: str, method: str, s: dict[str, Any], matches: float | None) -> str:
    """The summary.md row of a core summary (docs/FORMATS.md "Summary")."""
    fm = "" if matches is None else f"{matches:.0%}"
    return (
        f"| {name} | {method} | {s['pairs']} | {s['roe']['under_10']:.0%} | "
        f"{s['roe']['median_deg']:.2f} | {s['rte']['median_deg']:.2f} | "
        f"{s['time_ms_mean']:.0f} | {fm} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", default=",".join(SETS), help=f"comma list of {list(SETS)}")
    parser.add_argument("--methods", default=",".join(CLI_METHODS + BASELINES))
    parser.add_argument("--max-pairs", type=int, default=60)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "two_stage")
    parser.add_argument(
        "--reuse",
        default="",
        help="comma list of methods whose records OUT/SET/METHOD.json of an earlier run on the "
        "same pair lists are summarised instead of run again (e.g. the slow baselines)",
    )
    parser.add_argument(
        "--no-intrinsics",
        action="store_true",
        help="drop k_a/k_b from the pair lists (and no EXIF): the methods estimate or choose "
        "the focal length; the baselines, which need K, are refused",
    )
    parser.add_argument(
        "--cli-args", default="", help="more `relpose infer` flags, e.g. '--focal-support 0.8'"
    )
    args = parser.parse_args(argv)
    if args.no_intrinsics and set(args.methods.split(",")) - set(CLI_METHODS):
        parser.error("--no-intrinsics runs only the relpose methods (cnn, features, two-stage)")
    if not SHARED.is_dir() or not CLI.is_file():
        print(f"needs {SHARED} and {CLI} (cargo build --release)", file=sys.stderr)
        return 2
    summaries: list[dict[str, Any]] = []
    lines = [
        "| set | method | pairs | ROE <= 10 | median ROE | median RTE | ms / pair | from matches |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in args.sets.split(","):
        out = args.out / name
        pairs = pair_list(name, out, args.max_pairs, args.no_intrinsics)
        for method in args.methods.split(","):
            started = time.perf_counter()
            if method in args.reuse.split(","):
                records = _relpose.read_estimates(out / f"{method}.json")
            elif method in CLI_METHODS:
                records = run_cli(method, pairs, out, args.threads, args.cli_args.split())
            else:
                records = run_baseline(method, pairs, out)
            s = _relpose.summarise(records, set=name)
            summaries.append(s)
            lines.append(table_row(name, method, s, from_matches(records)))
            wall_s = time.perf_counter() - started
            print(name, method, json.dumps(s), f"wall {wall_s:.1f} s", flush=True)
    _relpose.write_summaries(args.out / "summary.json", summaries)
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
