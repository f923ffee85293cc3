"""The Ray Data pipeline (``python -m relpose.distributed``) against ``relpose infer --pairs``
on the same pair lists, at three sizes (images, pairs) of the real Middlebury dino (363 views,
640x480) in ../shared/data (or RELPOSE_SHARED_DATA).

    .venv/bin/python benches/ray_pipeline.py --out runs/ray        # needs ray[data]

Each size takes the first N views and an even subsample of the pairs among them (frustum
overlap > 0). Both sides run the embedded default model on a fresh local process: the CLI with
its own threads (``--threads``), the pipeline on a local Ray cluster started by the API
(``--threads`` actors of one ONNX thread each, for the encoder and the head). Timed: the CLI's
run (its stderr: decoding + encoder, head, total; model loading and writing excluded) and its
process wall time; the pipeline's stages (encoding the distinct images; the joins + head,
gathered on the driver), its run (from the first Ray Data stage to the file written, Ray
start-up excluded) and the Ray start-up. Both outputs are compared (max |q - q'|, |t - t'|).
Prints a Markdown table and writes ``OUT/ray_pipeline.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")
CLI = REPO / "target" / "release" / "relpose"

#: (images, pairs) of the three sizes.
SIZES = ((60, 1000), (180, 4000), (363, 10000))


def _pair_lists(out: Path, cli: Path) -> list[tuple[int, int, Path]]:
    full = out / "dino_all.json"
    if not full.exists():
        subprocess.run(
            [
                str(cli),
                "pairs",
                str(SHARED / "middlebury_dino"),
                "--min-overlap",
                "0",
                "--out",
                str(full),
            ],
            check=True,
            stderr=subprocess.DEVNULL,
        )
    pairs = json.loads(full.read_text())
    lists = []
    for n_images, n_pairs in SIZES:
        inside = [p for p in pairs if p["index_a"] < n_images and p["index_b"] < n_images]
        if len(inside) < n_pairs:
            raise SystemExit(f"only {len(inside)} pairs among the first {n_images} views")
        keep = np.linspace(0, len(inside) - 1, n_pairs).round().astype(int)
        path = out / f"dino_{n_images}_{n_pairs}.json"
        path.write_text(json.dumps([inside[i] for i in keep]))
        lists.append((n_images, n_pairs, path))
    return lists


def _cli(cli: Path, pairs: Path, out: Path, threads: int) -> dict[str, float]:
    start = time.perf_counter()
    run = subprocess.run(
        [
            str(cli),
            "infer",
            "--method",
            "cnn",
            "--pairs",
            str(pairs),
            "--out",
            str(out),
            "--threads",
            str(threads),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    m = re.search(
        r"in ([\d.]+) s .*decoding ([\d.]+) s, encoder ([\d.]+) s, head ([\d.]+) s", run.stderr
    )
    if m is None:
        raise SystemExit(f"unexpected relpose infer output: {run.stderr}")
    total, decode, encode, head = (float(x) for x in m.groups())
    return {"run_s": total, "decode_s": decode, "encode_s": encode, "head_s": head, "wall_s": wall}


def _ray(pairs: Path, out: Path, threads: int) -> dict[str, float]:
    import ray

    from relpose import distributed

    start = time.perf_counter()
    ray.init(num_cpus=threads, include_dashboard=False, log_to_driver=False)
    up = time.perf_counter() - start
    try:
        stats = distributed.estimate_pairs(pairs, out, actors=threads, threads=1)
    finally:
        ray.shutdown()
    return {
        "run_s": stats.total_s,
        "encode_s": stats.encode_s,
        "head_s": stats.head_s,
        "ray_init_s": up,
    }


def _max_diff(cli_json: Path, ray_parquet: Path) -> float:
    import pyarrow.parquet as pq

    ref = json.loads(cli_json.read_text())
    rows = pq.read_table(ray_parquet).to_pylist()
    worst = 0.0
    for r, row in zip(ref, rows, strict=True):
        for name, axes in (("q", "wxyz"), ("t", "xyz")):
            got = np.array([row[f"{name}_{a}"] for a in axes], dtype=float)
            worst = max(worst, float(np.max(np.abs(got - np.asarray(r[name])))))
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/ray"))
    ap.add_argument("--cli", type=Path, default=CLI)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    load_start = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    for n_images, n_pairs, path in _pair_lists(args.out, args.cli):
        cli_out = path.with_suffix(".cli.json")
        ray_out = path.with_suffix(".ray.parquet")
        c = _cli(args.cli, path, cli_out, args.threads)
        r = _ray(path, ray_out, args.threads)
        results.append(
            {
                "images": n_images,
                "pairs": n_pairs,
                "cli": c,
                "ray": r,
                "max_abs_diff": _max_diff(cli_out, ray_out),
                "load": os.getloadavg(),
            }
        )
        print(json.dumps(results[-1]), file=sys.stderr)
    meta = {
        "date": f"{started} - {time.strftime('%H:%M UTC', time.gmtime())}",
        "cpus": os.cpu_count(),
        "threads": args.threads,
        "load_at_start": load_start,
        "load_at_end": os.getloadavg(),
    }
    (args.out / "ray_pipeline.json").write_text(
        json.dumps({"meta": meta, "runs": results}, indent=1)
    )
    print(
        f"{meta['date']}, {meta['cpus']} CPUs, {args.threads} threads, load {load_start[0]:.1f} -> {meta['load_at_end'][0]:.1f}"
    )
    print(
        "| images | pairs | CLI run (encoder / head) | CLI pairs/s | Ray run (encode / join + head) "
        "| Ray pairs/s | Ray start-up | Ray / CLI time | max diff |"
    )
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for x in results:
        c, r = x["cli"], x["ray"]
        print(
            f"| {x['images']} | {x['pairs']} | {c['run_s']:.2f} s ({c['decode_s'] + c['encode_s']:.2f} / "
            f"{c['head_s']:.2f}) | {x['pairs'] / c['run_s']:.0f} | {r['run_s']:.2f} s "
            f"({r['encode_s']:.2f} / {r['head_s']:.2f}) | {x['pairs'] / r['run_s']:.0f} | "
            f"{r['ray_init_s']:.1f} s | {r['run_s'] / c['run_s']:.1f}x | {x['max_abs_diff']:.1e} |"
        )


if __name__ == "__main__":
    main()
