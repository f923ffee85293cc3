"""Rendering speed of ``relpose.synth.synth_pairs`` as the training loop sees it (numpy out).

Prints images per second (two per pair) at 227x227 for each family, with procedural textures
only and with scikit-image's bundled photographs as textures, best of ``--repeats`` batches:

    .venv/bin/python benches/synth_python.py
"""

from __future__ import annotations

import argparse
import os
import time

from relpose import synth


def rate(repeats: int, count: int, **kwargs: object) -> float:
    """Best images/s over ``repeats`` batches of ``count`` pairs."""
    synth.synth_pairs(0, 0, 2, **kwargs)  # builds and caches the texture bank
    best = 0.0
    for k in range(repeats):
        t0 = time.perf_counter()
        synth.synth_pairs(1, k * count, count, **kwargs)
        best = max(best, 2 * count / (time.perf_counter() - t0))
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--count", type=int, default=32, help="pairs per batch")
    p.add_argument("--size", default="227x227")
    a = p.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    photos = synth.skimage_textures_dir()
    print(
        f"{a.size}, batches of {a.count} pairs, best of {a.repeats}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}"
    )
    for family in ("object", "free", "mixed"):
        line = f"  {family:6s}: {rate(a.repeats, a.count, width=w, height=h, family=family):7.1f} images/s procedural"
        if photos is not None:
            line += f", {rate(a.repeats, a.count, width=w, height=h, family=family, textures_dir=str(photos)):7.1f} with photographs"
        print(line)


if __name__ == "__main__":
    main()
