"""CNN speed at the photographs' own size: `relpose infer --method cnn` on Strecha
fountain-P11 (11 images of 1536x1024), with a model at its fixed input size against the same
weights exported for any input size (`python -m relpose.train.export --input-size dynamic`;
the core then runs each image at its own size, XFeat at most 1024 px a side).

    RELPOSE_SHARED_DATA=../shared/data .venv/bin/python benches/native_resolution.py \\
        --model 227=runs/resolution/tuned-448x336@227x227 \\
        --model native=runs/resolution/tuned-448x336@dynamic --out runs/native_resolution

Per model, each run in a fresh process of the release CLI: one pair (wall seconds of the
whole process, model loading included, and its peak resident memory) and all 55 pairs of the
scene as one pair list (each image encoded once; wall seconds, seconds per pair, the core's
encoder and head seconds, peak memory). The best of `--repeat` runs. Prints the table and
writes it to OUT/summary.md with the machine's 1-minute load average before each run.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from relpose import _relpose

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")
CLI = REPO / "target" / "release" / "relpose"
SCENE = "strecha/fountain-P11"


def timed(cmd: list[str]) -> tuple[float, float, str]:
    """Wall seconds, peak resident MB and stderr of one process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err.strip()}")
    return wall, usage.ru_maxrss / 1024, err


def stages(stderr: str) -> str:
    """The encoder and head seconds of `relpose infer --pairs`'s summary line."""
    m = re.search(r"encoder ([0-9.]+) s, head ([0-9.]+) s", stderr)
    return "?" if m is None else f"{m.group(1)} / {m.group(2)}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", action="append", required=True, help="NAME=DIR (repeatable)")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "native_resolution")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    scene = SHARED / SCENE
    if not scene.is_dir() or not CLI.is_file():
        print(f"needs {scene} and {CLI} (cargo build --release)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    pairs = args.out / "pairs.json"
    subprocess.run(
        [str(CLI), "pairs", str(scene), "--min-overlap", "0", "--out", str(pairs)],
        check=True,
        capture_output=True,
    )
    listed = _relpose.read_pairs(pairs)
    first = listed[0]
    images = [str(pairs.parent / first["image_a"]), str(pairs.parent / first["image_b"])]
    lines = [
        f"{SCENE} (1536x1024), release CLI, --method cnn, threads {args.threads}, best of "
        f"{args.repeat}",
        "",
        "| model | one pair: wall s | peak MB | pairs | list: wall s | s / pair | encoder / head s "
        "| peak MB | load before |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for spec in args.model:
        name, _, folder = spec.partition("=")
        common = ["--method", "cnn", "--model", folder, "--threads", str(args.threads)]
        load = os.getloadavg()[0]
        one = min(timed([str(CLI), "infer", *images, *common]) for _ in range(args.repeat))
        out = args.out / f"{name}.json"
        many = min(
            timed([str(CLI), "infer", "--pairs", str(pairs), "--out", str(out), *common])
            for _ in range(args.repeat)
        )
        row = (
            f"| {name} | {one[0]:.2f} | {one[1]:.0f} | {len(listed)} | {many[0]:.2f} "
            f"| {many[0] / len(listed):.3f} | {stages(many[2])} | {many[1]:.0f} | {load:.1f} |"
        )
        lines.append(row)
        print(row, flush=True)
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
