"""The motion of each synthetic family: translation directions, rotation angles, baselines.

Writes the markdown table of docs/SYNTH.md ("Motion of each family"): for N pairs per family
(rendered tiny, the poses do not depend on the image size), the angle between the
translation direction t and the optical axis (folded: 0 = along +-z, forward or backward
motion; 90 = sideways), the share of t with t_z > 0 (camera B behind A), the relative rotation
angle and the baseline over the viewing distance.

    .venv/bin/python scripts/synth_motion_stats.py --pairs 400 > /tmp/motion.md
"""

from __future__ import annotations

import argparse

import numpy as np

from relpose.synth import synth_pairs

FAMILIES = (
    ("object", "dtu49"),
    ("object", "ring"),
    ("object", "cap"),
    ("free", "random"),
    ("forward", "random"),
    ("handheld", "random"),
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=400, help="pairs per family")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    print(
        "| family:rig | pairs | t within 30 deg of the axis | 30-60 | 60-90 (sideways) "
        "| t_z > 0 (B behind A) | median rotation (deg) | median baseline / distance |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for family, rig in FAMILIES:
        d = synth_pairs(
            a.seed, 0, a.pairs, 16, 12, family=family, rig=rig, supersample=1, noise=False
        )
        t = np.asarray(d["t"])
        off_axis = np.degrees(np.arccos(np.clip(np.abs(t[:, 2]), 0.0, 1.0)))
        bins = [np.mean(off_axis < 30), np.mean((off_axis >= 30) & (off_axis < 60))]
        bins.append(1.0 - sum(bins))
        cells = " | ".join(f"{100 * b:.0f} %" for b in bins)
        print(
            f"| {family}:{rig} | {len(t)} | {cells} | {100 * np.mean(t[:, 2] > 0):.0f} % "
            f"| {np.median(d['rotation_deg']):.1f} | {np.median(d['baseline']):.3f} |"
        )


if __name__ == "__main__":
    main()
