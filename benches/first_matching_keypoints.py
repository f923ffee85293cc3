"""How many keypoints the first matching needs: `relpose infer --pairs` (default method) on
pair lists with ground truth at several `--keypoints`, in one run, each list and count in turn.

    .venv/bin/python benches/first_matching_keypoints.py --pairs LIST [--pairs LIST ...] \\
        [--keypoints 1024 2048] [--repeats 2] [--relpose BIN] [--out runs/first_keypoints]

Prints per list and count: pairs, the least wall seconds of the whole process over the
repeats (networks loaded included), seconds per pair, AUC@5/10/20 of max(ROE, RTE), the
median ROE and RTE of the poses (the core's summary), the mean confidence and the pairs given
the CNN's pose. Each run's records go to OUT/LIST-KEYPOINTS.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from relpose.report import summarise

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=Path, action="append", required=True)
    ap.add_argument("--keypoints", type=int, nargs="+", default=[1024, 2048])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--relpose", type=Path, default=REPO / "target" / "release" / "relpose")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "first_keypoints")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    best: dict[tuple[str, int], float] = {}
    for _ in range(args.repeats):
        for lst in args.pairs:
            name = lst.parent.name if lst.stem == "pairs" else lst.stem
            for k in args.keypoints:
                out = args.out / f"{name}-{k}.json"
                started = time.perf_counter()
                command = [str(args.relpose), "infer", "--pairs", str(lst), "--keypoints", str(k)]
                done = subprocess.run(
                    [*command, "--no-exif", "--threads", "2", "--out", str(out)],
                    capture_output=True,
                    text=True,
                    check=False,
                )
                wall = time.perf_counter() - started
                if done.returncode != 0:
                    print(f"{lst} at {k}: {done.stderr.strip()}", file=sys.stderr)
                    return 1
                best[(name, k)] = min(wall, best.get((name, k), float("inf")))
    print(
        "| list | keypoints | pairs | wall s | s / pair | AUC@5 / 10 / 20 | ROE / RTE median "
        "(deg) | mean confidence | CNN's pose |"
    )
    print("| --- | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: |")
    for (name, k), wall in best.items():
        records = json.loads((args.out / f"{name}-{k}.json").read_text())
        s = summarise(records)
        posed = [r for r in records if not r["failed"]]
        conf = sum(r["confidence"] for r in posed) / max(len(posed), 1)
        cnn = sum(r.get("source") == "cnn" for r in records)
        print(
            f"| {name} | {k} | {len(records)} | {wall:.1f} | {wall / len(records):.3f} | "
            f"{s['auc_5'] * 100:.1f} / {s['auc_10'] * 100:.1f} / {s['auc_20'] * 100:.1f} | "
            f"{s['roe']['median_deg']:.3f} / {s['rte']['median_deg']:.3f} | {conf:.2f} | {cnn} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
