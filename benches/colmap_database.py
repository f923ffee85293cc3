"""COLMAP's incremental mapper on the database ``relpose export-colmap`` writes
(docs/RESULTS.md, "COLMAP from relpose's database"): how many images it registers, and how
close the reconstruction's relative poses are to the pair list's ground truth.

    .venv/bin/python benches/colmap_database.py --pairs PAIRS [--images DIR] [--no-k]
        [--work runs/colmap_database]

PAIRS is a pair list with ground truth (``relpose pairs``). ``--no-k`` drops its K first, so
that relpose estimates the focal lengths and COLMAP refines SIMPLE_RADIAL cameras. Prints the
export's and the mapper's wall times, the images registered (of those in the list), the 3D
points, the mean reprojection error, and the median and largest ROE / RTE (degrees) over the
list's pairs between the reconstruction's cameras (a pair with an unregistered image counts as
180 degrees). The exported database and the model stay in ``--work``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pycolmap

REPO = Path(__file__).resolve().parent.parent
CLI = REPO / "target" / "release" / "relpose"


def angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=Path, required=True)
    ap.add_argument("--images", type=Path, help="folder relative image paths are relative to")
    ap.add_argument("--no-k", action="store_true", help="drop the pair list's K")
    ap.add_argument("--work", type=Path, default=Path("runs/colmap_database"))
    args = ap.parse_args()

    listed = json.loads(args.pairs.read_text())
    if args.work.exists():
        shutil.rmtree(args.work)
    args.work.mkdir(parents=True)
    images_dir = args.images or args.pairs.parent
    pairs = args.pairs
    if args.no_k:
        stripped = [{**p, "k_a": None, "k_b": None} for p in listed]
        for p in stripped:  # keep the images where they are
            for side in ("image_a", "image_b"):
                p[side] = str((images_dir / p[side]).resolve())
        pairs = args.work / "pairs_no_k.json"
        pairs.write_text(json.dumps(stripped))
    db = args.work / "database.db"
    cmd = [str(CLI), "export-colmap", "--pairs", str(pairs), "--out", str(db)]
    if args.images and not args.no_k:
        cmd += ["--images", str(args.images)]
    started = time.perf_counter()
    export = subprocess.run(cmd, check=True, capture_output=True, text=True)
    export_s = time.perf_counter() - started
    summary = [line for line in export.stderr.splitlines() if str(db) in line]

    names = {Path(p[s]).name for p in listed for s in ("image_a", "image_b")}
    root = {(images_dir / p[s]).resolve().parent for p in listed for s in ("image_a", "image_b")}
    if len(root) != 1:
        raise SystemExit("the images of the list are in several folders")
    sparse = args.work / "sparse"
    sparse.mkdir()
    started = time.perf_counter()
    maps = pycolmap.incremental_mapping(str(db), str(root.pop()), str(sparse))
    map_s = time.perf_counter() - started
    rec = max(maps.values(), key=lambda r: r.num_reg_images()) if maps else None
    pose = (
        {im.name.rsplit("/", 1)[-1]: im.cam_from_world() for im in rec.images.values()}
        if rec
        else {}
    )
    roe, rte = [], []
    for p in listed:
        a, b = (Path(p[s]).name for s in ("image_a", "image_b"))
        if a not in pose or b not in pose:
            roe.append(180.0)
            rte.append(180.0)
            continue
        ra, rb = pose[a].rotation.matrix(), pose[b].rotation.matrix()
        r = rb @ ra.T
        t = pose[b].translation - r @ pose[a].translation
        w, x, y, z = p["q"]
        roe.append(angle_deg(r.T @ pycolmap.Rotation3d(np.array([x, y, z, w])).matrix()))
        cos = float(np.dot(t / np.linalg.norm(t), np.asarray(p["t"]) / np.linalg.norm(p["t"])))
        rte.append(float(np.degrees(np.arccos(np.clip(cos, -1, 1)))))
    print(f"pairs: {len(listed)} over {len(names)} images ({'no K' if args.no_k else 'with K'})")
    print(f"export-colmap: {export_s:.1f} s; {summary[0] if summary else export.stderr.strip()}")
    print(f"mapper: {map_s:.1f} s, {len(maps)} model(s)")
    if rec is None:
        print("registered: 0")
        return
    print(
        f"registered: {rec.num_reg_images()} of {len(names)} images, {rec.num_points3D()} points, "
        f"mean reprojection error {rec.compute_mean_reprojection_error():.2f} px"
    )
    print(
        f"ROE median {np.median(roe):.2f} max {max(roe):.2f} deg; "
        f"RTE median {np.median(rte):.2f} max {max(rte):.2f} deg (the list's {len(roe)} pairs)"
    )


if __name__ == "__main__":
    main()
