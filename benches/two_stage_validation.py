"""Validation of the two-stage defaults on synthetic scans (never on the reported real sets).

    target/release/relpose synth --out runs/val/tex --rig dtu49 --size 640x480 --seed 101 --noise
    target/release/relpose synth --out runs/val/flat --rig dtu49 --size 640x480 --seed 102 \\
        --noise --textureless
    .venv/bin/python benches/two_stage_validation.py runs/val/tex runs/val/flat
    .venv/bin/python benches/two_stage_validation.py --cli runs/val/tex runs/val/flat   # LighterGlue

For each scan: 40 pairs evenly drawn from its pairs with overlap >= 0.5, XFeat features
(``relpose.features``), the CNN pose (``relpose.Estimator``), then for each combination of
match filter (mutual nearest neighbours; + cosine > 0.82; + ratio 0.9), RANSAC sample cap
(2000, 10000), prior (none, CNN with sigma 15 degrees) and decision threshold (15, 30
inliers): the share of pairs under 10 degrees ROE with the matches' pose alone, with the
decision (matches' pose from that many inliers, else the CNN's), the CNN's share, and the
time per pair of matching + solving.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import relpose
from relpose import features, geometry, metrics

CLI = Path(__file__).resolve().parent.parent / "target" / "release" / "relpose"


def pairs_of(scan: Path, n: int = 40) -> list[dict]:
    every = scan / "all_pairs.json"
    cmd = [str(CLI), "pairs", "--dtu", str(scan / "Rectified" / "scan1"), "--min-overlap", "0.5"]
    subprocess.run([*cmd, "--out", str(every)], check=True, capture_output=True)
    pairs = json.loads(every.read_text())
    keep = np.linspace(0, len(pairs) - 1, n).round().astype(int)
    return [pairs[i] for i in keep]


def main(scans: list[str]) -> None:
    xfeat = features.XFeat(threads=2)
    cnn = relpose.Estimator(threads=2, method="cnn")
    for scan in map(Path, scans):
        pairs = pairs_of(scan)
        cache: dict[str, features.Features] = {}
        for p in pairs:
            for k in ("image_a", "image_b"):
                if p[k] not in cache:
                    cache[p[k]] = xfeat.detect(p[k])
        priors = cnn.estimate_batch([(p["image_a"], p["image_b"]) for p in pairs])
        cnn_roe = np.array([metrics.rotation_error_deg(c.q, p["q"]) for c, p in zip(priors, pairs)])
        filters = [{}, {"min_cossim": 0.82}, {"ratio": 0.9}]
        for filt, iters, sigma in itertools.product(filters, [2000, 10000], [None, 15.0]):
            roe, inliers = [], []
            start = time.perf_counter()
            for p, prior in zip(pairs, priors, strict=True):
                fa, fb = cache[p["image_a"]], cache[p["image_b"]]
                idx, sim = features.match_descriptors(fa.descriptors, fb.descriptors, **filt)
                k1, k2 = (np.array(p[k]).reshape(3, 3) for k in ("k_a", "k_b"))
                extra = {} if sigma is None else {"prior": prior, "prior_sigma_deg": sigma}
                try:
                    r = geometry.estimate_relative_pose(
                        fa.keypoints[idx[:, 0]].astype(np.float64),
                        fb.keypoints[idx[:, 1]].astype(np.float64),
                        k1,
                        k2,
                        scores=sim.astype(np.float64),
                        max_iterations=iters,
                        **extra,
                    )
                    roe.append(metrics.rotation_error_deg(r.pose.q, p["q"]))
                    inliers.append(r.num_inliers)
                except relpose.RelposeError:
                    roe.append(180.0)
                    inliers.append(0)
            ms = (time.perf_counter() - start) / len(pairs) * 1e3
            for min_inliers in (15, 30):
                decided = np.where(np.array(inliers) >= min_inliers, roe, cnn_roe)
                print(
                    f"{scan.name} filter={filt} max_iterations={iters} prior_sigma={sigma} "
                    f"min_inliers={min_inliers}: matches {np.mean(np.array(roe) < 10):.0%}, "
                    f"decided {np.mean(decided < 10):.0%} (median {np.median(decided):.2f}), "
                    f"cnn {np.mean(cnn_roe < 10):.0%}, {ms:.0f} ms/pair",
                    flush=True,
                )


def main_cli(scans: list[str], keypoints: tuple[int, ...] = (1024, 2048), n: int = 20) -> None:
    """The release CLI (``--matcher lighterglue``, the core's LighterGlue is not in the Python
    package) on each scan: cnn, then features and two-stage at each keypoint budget: share
    under 10 degrees, median ROE, share from matches, ms per pair; per-pair records under
    ``<scan>/cli/``."""
    for scan in map(Path, scans):
        pairs = pairs_of(scan, n)
        out = scan / "cli"
        out.mkdir(exist_ok=True)
        (out / "pairs.json").write_text(json.dumps(pairs))
        runs = [("cnn", [])] + [
            (m, ["--matcher", "lighterglue", "--keypoints", str(k)])
            for k in keypoints
            for m in ("features", "two-stage")
        ]
        for method, extra in runs:
            name = method + "".join(extra[1::2]).replace("lighterglue", "-lg-")
            path = out / f"{name}.json"
            cmd = [str(CLI), "infer", "--pairs", str(out / "pairs.json"), "--method", method]
            subprocess.run([*cmd, *extra, "--threads", "2", "--out", str(path)], check=True)
            recs = json.loads(path.read_text())
            roe = np.array([180.0 if r["failed"] else r["roe_deg"] for r in recs])
            src = np.mean([r.get("source") == "matches" for r in recs])
            ms = np.mean([r["time_ms"] for r in recs])
            print(
                f"{scan.name} {name}: under 10 {np.mean(roe < 10):.0%}, median "
                f"{np.median(roe):.2f}, from matches {src:.0%}, {ms:.0f} ms/pair",
                flush=True,
            )


if __name__ == "__main__":
    if sys.argv[1:2] == ["--cli"]:
        main_cli(sys.argv[2:])
    else:
        main(sys.argv[1:])
