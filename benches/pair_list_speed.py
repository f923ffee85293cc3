"""Wall time of `relpose infer --pairs` on long pair lists of 1536x1024 photographs: every pair
of Strecha castle-P30 (30 images, 435 pairs) and fountain-P11 (11 images, 55 pairs), 490
pairs over 41 images, with their intrinsics.

    RELPOSE_SHARED_DATA=../shared/data .venv/bin/python benches/pair_list_speed.py \\
        --out runs/pair_list_speed

Runs the release CLI (features and embeddings computed once per image) with the default
method (two-stage), two-stage with a second matching at up to 2048 keypoints instead of 4096
(`--max-keypoints 2048`), without the second matching (`--max-keypoints 1024`) and the CNN
alone, and prints per run: pairs, wall seconds of the whole process (model loading
included), seconds per pair, the share of pairs whose pose came from matches, the share with
ROE at or under 10 degrees and the median ROE (the core's summary of the records against the
lists' ground truth), and the 1-minute load average before the run (`os.getloadavg`; it
still holds the previous run's own load), since wall time on a shared machine is not a
property of the program. Writes each run's estimate records to OUT/NAME.json and the table to
OUT/summary.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from relpose import _relpose

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")
CLI = REPO / "target" / "release" / "relpose"
SCENES = ("strecha/castle-P30", "strecha/fountain-P11")
#: run name -> (records file in OUT, CLI arguments)
RUNS = {
    "two-stage (default)": ("two-stage.json", []),
    "two-stage --max-keypoints 2048": ("two-stage-2048.json", ["--max-keypoints", "2048"]),
    "two-stage --max-keypoints 1024": ("two-stage-1024.json", ["--max-keypoints", "1024"]),
    "cnn": ("cnn.json", ["--method", "cnn"]),
}


def pair_list(out: Path) -> Path:
    """Every pair of the scenes (frustum overlap above 0) in one list."""
    pairs = []
    for scene in SCENES:
        part = out / f"{Path(scene).name}.json"
        cmd = [str(CLI), "pairs", str(SHARED / scene), "--min-overlap", "0", "--out", str(part)]
        subprocess.run(cmd, check=True, capture_output=True)
        pairs += _relpose.read_pairs(part)
    path = out / "pairs.json"
    _relpose.write_pairs(path, pairs)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "pair_list_speed")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", default=",".join(RUNS), help=f"comma list of {list(RUNS)}")
    args = parser.parse_args(argv)
    if not SHARED.is_dir() or not CLI.is_file():
        print(f"needs {SHARED} and {CLI} (cargo build --release)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    pairs = pair_list(args.out)
    n_pairs = len(_relpose.read_pairs(pairs))
    lines = [
        f"{n_pairs} pairs over {len(SCENES)} scenes, 1536x1024, threads {args.threads}",
        "",
        "| run | pairs | wall s | s / pair | from matches | ROE <= 10 | median ROE | load before |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in args.runs.split(","):
        file, extra = RUNS[name]
        out = args.out / file
        load = os.getloadavg()[0]
        cmd = [str(CLI), "infer", "--pairs", str(pairs), "--no-exif", *extra]
        cmd += ["--threads", str(args.threads), "--out", str(out)]
        started = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - started
        records = _relpose.read_estimates(out)
        sources = [r.get("source") for r in records]
        matches = (
            f"{sum(s == 'matches' for s in sources) / len(records):.0%}" if any(sources) else ""
        )
        roe = _relpose.summarise(records)["roe"]
        row = (
            f"| {name} | {len(records)} | {wall:.1f} | {wall / len(records):.3f} | {matches} | "
            f"{roe['under_10']:.0%} | {roe['median_deg']:.2f} | {load:.1f} |"
        )
        lines.append(row)
        print(row, flush=True)
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
