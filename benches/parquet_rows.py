"""Memory and time of reading a Parquet list of many small rows (issue: a 169 KB file of 1e6
rows took 9.8 GB to read): writes N identical pair rows and estimate rows with relpose's own
writer (a file of about 100 KB), then reads them in fresh processes, `relpose export-colmap`
on the estimates and Python `read_pairs` on the pairs, and prints each one's wall time and
peak resident memory.

    .venv/bin/python benches/parquet_rows.py --rows 1000000 --relpose target/release/relpose
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAIR = {"scene": "s", "index_a": 0, "index_b": 1, "id_a": "a", "id_b": "b"}
PAIR |= {"image_a": "a.png", "image_b": "b.png"}
ESTIMATE = {"method": "m", "id_a": "a", "id_b": "b", "image_a": "a.png", "image_b": "b.png"}
ESTIMATE |= {"q": [1.0, 0.0, 0.0, 0.0], "t": [0.0, 0.0, 1.0], "failed": False, "time_ms": 1.0}


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and peak resident memory (GB) of `cmd` run as a child (its own rusage)."""
    start = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{cmd[:2]} failed")
    return wall, usage.ru_maxrss / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--relpose", default="target/release/relpose")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        pairs, estimates = Path(tmp, "pairs.parquet"), Path(tmp, "estimates.parquet")
        # Written by a child, so that this process stays small.
        write = "from relpose.baselines.records import write_estimates, write_pairs; "
        write += f"write_pairs({str(pairs)!r}, [{PAIR!r}] * {args.rows}); "
        write += f"write_estimates({str(estimates)!r}, [{ESTIMATE!r}] * {args.rows})"
        subprocess.run([sys.executable, "-c", write], check=True)
        print(
            f"{args.rows} rows: pairs {pairs.stat().st_size} B, estimates "
            f"{estimates.stat().st_size} B"
        )
        export = [args.relpose, "export-colmap", "--estimates", str(estimates)]
        export += ["--out", os.path.join(tmp, "tvg.txt")]
        wall, gb = timed(export)
        print(f"relpose export-colmap: {wall:.1f} s, peak {gb:.2f} GB")
        read = [sys.executable, "-c"]
        read += [f"from relpose._relpose import read_pairs; read_pairs({str(pairs)!r})"]
        wall, gb = timed(read)
        print(f"python read_pairs: {wall:.1f} s, peak {gb:.2f} GB")


if __name__ == "__main__":
    main()
