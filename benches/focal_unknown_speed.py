"""Time and accuracy of `relpose eval` on pair lists with their K and with K dropped (the
focal length estimated from the matches), for one or more binaries in one run: issue 32's
"without K at most 1.3x the time with K" (benches/README.md, "Without intrinsics").

    .venv/bin/python benches/focal_unknown_speed.py --pairs PAIRS [--pairs PAIRS ...]
        [--relpose LABEL=BIN ...] [--every N] [--repeats R] [--work runs/focal_unknown_speed]

Each PAIRS is a pair list with ground truth (``relpose pairs``); ``--every N`` keeps every Nth
pair. Each binary (default: target/release/relpose) runs the default method on each list with
K and without, the binaries in turn on each list, with 2 threads, R times (1). Prints the
shortest wall time per pair of the R (the process, networks loaded included), the least CPU
time per pair (steadier on a shared machine), the no-K / with-K ratios of each binary,
AUC@5/10/20 of max(ROE, RTE) and the median ROE / RTE, from the core's summary.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CLI = REPO / "target" / "release" / "relpose"


def lists(pairs: Path, every: int, work: Path) -> tuple[Path, Path]:
    """The list (every Nth pair, image paths absolute) with its K and without."""
    listed = json.loads(pairs.read_text())[::every]
    for p in listed:
        for side in ("image_a", "image_b"):
            p[side] = str((pairs.parent / p[side]).resolve())
    with_k, no_k = work / f"{pairs.stem}.json", work / f"{pairs.stem}_no_k.json"
    with_k.write_text(json.dumps(listed))
    no_k.write_text(json.dumps([{**p, "k_a": None, "k_b": None} for p in listed]))
    return with_k, no_k


def evaluate(binary: Path, pairs: Path, out: Path) -> tuple[float, float, dict]:
    """Wall and CPU seconds (user + system, both threads) of one run, and its summary."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(
        [binary, "eval", "--pairs", pairs, "--out-dir", out, "--format", "json", "--threads", "2"],
        check=True,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    (summary,) = json.loads(done.stdout)
    return wall, cpu, summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=Path, action="append", required=True)
    ap.add_argument("--relpose", action="append", help="LABEL=BIN (repeatable)")
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--work", type=Path, default=Path("runs/focal_unknown_speed"))
    args = ap.parse_args()
    binaries = [b.split("=", 1) for b in args.relpose or [f"relpose={CLI}"]]
    args.work.mkdir(parents=True, exist_ok=True)
    print(
        "list            binary    K     pairs  s/pair  no-K/K  cpu s/pair  no-K/K"
        "  AUC@5  AUC@10  AUC@20  ROE med  RTE med"
    )
    for pairs in args.pairs:
        with_k, no_k = lists(pairs, args.every, args.work)
        for label, binary in binaries:
            wall, cpu = {}, {}
            for k, listed in (("given", with_k), ("none", no_k)):
                out = args.work / f"{pairs.stem}_{label}_{k}"
                runs = [evaluate(Path(binary), listed, out) for _ in range(args.repeats)]
                w, _, s = min(runs, key=lambda r: r[0])
                wall[k], cpu[k] = w / s["pairs"], min(r[1] for r in runs) / s["pairs"]
                ratio = f"{wall['none'] / wall['given']:6.2f}x" if k == "none" else ""
                cpu_ratio = f"{cpu['none'] / cpu['given']:6.2f}x" if k == "none" else ""
                print(
                    f"{pairs.stem[:15]:15} {label[:9]:9} {k:5} {s['pairs']:5d} "
                    f"{wall[k]:7.3f} {ratio:>7} {cpu[k]:11.3f} {cpu_ratio:>7} "
                    f"{100 * s['auc_5']:6.1f} "
                    f"{100 * s['auc_10']:7.1f} {100 * s['auc_20']:7.1f} "
                    f"{s['roe']['median_deg']:8.2f} {s['rte']['median_deg']:8.2f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
