"""Synthetic pairs on disk: images + a pair list, so every tool (the report, ``relpose eval``) reads them.

``python -m relpose.baselines.synthset --seed 900002 --count 200 --size 640x480 --out DIR``
renders ``count`` pairs with the core's scene generator (``relpose._relpose.synth_pairs``)
and writes ``DIR/images/{index}_a.png``, ``{index}_b.png`` and ``DIR/pairs.json`` in the
"Pair list" format. The scene name says whether a pair is textured (``synth-textured`` /
``synth-textureless``), so the report can split them. Use seeds other than training's: the
same (seed, index) always gives the same scene.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from relpose.baselines.records import Pair, write_pairs
from relpose.baselines.views import EvalSize
from relpose.synth import skimage_textures_dir, synth_pairs

__all__ = ["main", "write_synthetic_pairs"]


def write_synthetic_pairs(
    out: Path,
    seed: int,
    count: int,
    size: tuple[int, int],
    start: int = 0,
    family: str = "mixed",
    rig: str = "random",
    textureless_share: float = 0.3,
) -> list[Pair]:
    """Renders ``count`` pairs of the stream ``seed`` from ``start`` and writes them under ``out``."""
    d: dict[str, Any] = dict(
        synth_pairs(
            seed,
            start,
            count,
            size[0],
            size[1],
            family=family,
            rig=rig,
            textureless_share=textureless_share,
            textures_dir=skimage_textures_dir(),
        )
    )
    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    pairs: list[Pair] = []
    for i in range(count):
        index = int(d["index"][i])
        names = []
        for side in ("a", "b"):
            path = images / f"{index:06d}_{side}.png"
            cv2.imwrite(
                str(path), cv2.cvtColor(np.asarray(d[f"image_{side}"][i]), cv2.COLOR_RGB2BGR)
            )
            names.append(path)
        pose_a, pose_b = np.asarray(d["pose_a"][i]), np.asarray(d["pose_b"][i])
        c_a = -pose_a[:, :3].T @ pose_a[:, 3]
        c_b = -pose_b[:, :3].T @ pose_b[:, 3]
        pairs.append(
            {
                "scene": f"synth-{'textured' if bool(d['textured'][i]) else 'textureless'}",
                "index_a": 2 * index,
                "index_b": 2 * index + 1,
                "id_a": f"{seed}:{index}:a",
                "id_b": f"{seed}:{index}:b",
                "image_a": str(names[0].resolve()),
                "image_b": str(names[1].resolve()),
                "size_a": list(size),
                "size_b": list(size),
                "k_a": np.asarray(d["k_a"][i]).ravel().tolist(),
                "k_b": np.asarray(d["k_b"][i]).ravel().tolist(),
                "q": np.asarray(d["q"][i]).tolist(),
                "t": np.asarray(d["t"][i]).tolist(),
                "overlap": 1.0,
                "baseline": float(np.linalg.norm(c_a - c_b)),
                "axis_angle_deg": float(
                    np.degrees(np.arccos(np.clip(pose_a[2, :3] @ pose_b[2, :3], -1.0, 1.0)))
                ),
            }
        )
    write_pairs(out / "pairs.json", pairs)
    return pairs


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point."""
    p = argparse.ArgumentParser(
        prog="python -m relpose.baselines.synthset",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--seed", type=int, required=True, help="scene stream (use one training never saw)"
    )
    p.add_argument("--start", type=int, default=0, help="first sample index")
    p.add_argument("--count", type=int, required=True, help="number of pairs")
    p.add_argument("--size", default="640x480", help="rendered image size WxH")
    p.add_argument("--family", default="mixed", help="object, free or mixed")
    p.add_argument("--rig", default="random", help="dtu49, dtu64, ring, cap or random")
    p.add_argument(
        "--textureless-share", type=float, default=0.3, help="share of textureless scenes"
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    a = p.parse_args(argv)
    size = EvalSize(a.size).size
    if size is None:
        p.error("--size must be WxH")
    pairs = write_synthetic_pairs(
        a.out, a.seed, a.count, size, a.start, a.family, a.rig, a.textureless_share
    )
    textured = sum(1 for x in pairs if x["scene"] == "synth-textured")
    print(
        f"wrote {len(pairs)} pairs ({textured} textured, {len(pairs) - textured} textureless) to {a.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
