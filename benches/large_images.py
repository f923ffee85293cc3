"""Two-stage on large photographs: pairs of Strecha castle-P30 upscaled 3x (4608x3072, bicubic:
the size of a 14-megapixel photograph, though not its detail) with their intrinsics scaled
alike, through `relpose infer --pairs` at XFeat's default working resolution
(`--feature-max-side 1600`) and at the stored size (`--feature-max-side 0`).

    RELPOSE_SHARED_DATA=../shared/data .venv/bin/python benches/large_images.py \\
        --out runs/large_images [--pairs 6]

Prints per run: wall seconds of the process, seconds per pair, peak resident memory (of the
child process, `resource.getrusage`), the share of poses from matches, median inliers, and the
median ROE against the scaled ground truth (the core's summary). The pairs: the first N of
castle's frustum-overlap pairs (overlap >= 0.3), in the reader's order.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from PIL import Image

from relpose import _relpose

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")
CLI = REPO / "target" / "release" / "relpose"
SCALE = 3
RUNS = {"default (1600)": [], "stored size (0)": ["--feature-max-side", "0"]}


def large_pairs(out: Path, count: int) -> Path:
    """The first `count` castle pairs, their images upscaled SCALE times into OUT/images."""
    listed = out / "castle.json"
    scene = SHARED / "strecha" / "castle-P30"
    cmd = [str(CLI), "pairs", str(scene), "--min-overlap", "0.3", "--out", str(listed)]
    subprocess.run(cmd, check=True, capture_output=True)
    pairs = _relpose.read_pairs(listed)[:count]
    images = out.resolve() / "images"
    images.mkdir(parents=True, exist_ok=True)
    for p in pairs:
        for side in ("a", "b"):
            src = Path(p[f"image_{side}"])
            if not src.is_absolute():
                src = listed.parent / src
            dst = images / src.name
            if not dst.exists():
                with Image.open(src) as im:
                    im.resize((im.width * SCALE, im.height * SCALE), Image.Resampling.BICUBIC).save(
                        dst, quality=92
                    )
            p[f"image_{side}"] = str(dst)
            k = p[f"k_{side}"]  # row-major 3x3: the first two rows scale
            p[f"k_{side}"] = [v * SCALE for v in k[:6]] + list(k[6:])
            w, h = p[f"size_{side}"]
            p[f"size_{side}"] = [w * SCALE, h * SCALE]
    path = out / "pairs.json"
    _relpose.write_pairs(path, pairs)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "large_images")
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    if not SHARED.is_dir() or not CLI.is_file():
        print(f"needs {SHARED} and {CLI} (cargo build --release)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    pairs = large_pairs(args.out, args.pairs)
    lines = [
        f"castle-P30 pairs at {SCALE}x (4608x3072), threads {args.threads}",
        "",
        "| run | pairs | wall s | s / pair | peak MB | from matches | median inliers | median ROE |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for i, (name, extra) in enumerate(RUNS.items()):
        out = args.out / f"run{i}.json"
        cmd = [str(CLI), "infer", "--pairs", str(pairs), *extra]
        cmd += ["--threads", str(args.threads), "--out", str(out)]
        started = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - started
        # the largest child so far: run the larger-memory setting last (it is: stored size)
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        records = _relpose.read_estimates(out)
        matches = sum(r.get("source") == "matches" for r in records) / len(records)
        inliers = statistics.median(r.get("inliers") or 0 for r in records)
        roe = _relpose.summarise(records)["roe"]
        row = (
            f"| {name} | {len(records)} | {wall:.1f} | {wall / len(records):.2f} | {peak_mb:.0f} "
            f"| {matches:.0%} | {inliers:.0f} | {roe['median_deg']:.2f} |"
        )
        lines.append(row)
        print(row, flush=True)
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
