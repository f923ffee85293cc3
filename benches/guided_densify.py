"""A rejected idea, kept so that its figures can be rerun: refine two-stage's pose from the
best 1024 keypoints' LighterGlue matches with mutual nearest neighbours over all 4096
keypoints restricted to a band of BAND pixels (default 2) around the pose's epipolar lines,
re-solved with the core's LO-RANSAC; prints per pair (pose from matches, 30 inliers or more)
the inliers and ROE before, the guided matches, inliers and ROE after, and the medians.

    .venv/bin/python benches/guided_densify.py runs/two_stage_k/fountain/pairs.json [BAND]

Measured 2026-12-15 (docs/RESULTS.md, two-stage): fountain median ROE 0.19 -> 0.14 degrees,
castle 0.41 -> 0.40, while wrong poses gained 500-1000 guided inliers too; not shipped.
"""

import json
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort

from relpose import features, geometry, metrics
from relpose import features_export as fe

REPO = Path(__file__).resolve().parent.parent
so = ort.SessionOptions()
so.intra_op_num_threads, so.inter_op_num_threads = 2, 1
lg = ort.InferenceSession(
    str(REPO / "models/xfeat/lighterglue.onnx"), so, providers=["CPUExecutionProvider"]
)
xfeat = features.XFeat(top_k=4096, threads=2)
band = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
pairs = json.loads(Path(sys.argv[1]).read_text())[:40]
cache = {}


def skew(t):
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])


res = []
for p in pairs:
    for k in ("image_a", "image_b"):
        if p[k] not in cache:
            cache[p[k]] = xfeat.detect(p[k])
    fa, fb = cache[p["image_a"]], cache[p["image_b"]]
    ka = np.array(p["k_a"]).reshape(3, 3)
    kb = np.array(p["k_b"]).reshape(3, 3)
    n = 1024
    m, s = fe.run_lighterglue(
        lg,
        fa.keypoints[:n],
        fb.keypoints[:n],
        fa.descriptors[:n],
        fb.descriptors[:n],
        fa.image_size,
        fb.image_size,
    )
    if len(m) < 5:
        continue
    x1 = fa.keypoints[m[:, 0]].astype(float)
    x2 = fb.keypoints[m[:, 1]].astype(float)
    est = geometry.estimate_relative_pose(
        x1, x2, ka, kb, threshold=1.0, scores=s, max_iterations=10000
    )
    if est.num_inliers < 30:
        continue
    roe0 = metrics.rotation_error_deg(est.pose.q, p["q"])
    R, t = est.pose.R, est.pose.t
    F = np.linalg.inv(kb).T @ skew(t) @ R @ np.linalg.inv(ka)
    A = np.c_[fa.keypoints, np.ones(len(fa))].astype(float)
    B = np.c_[fb.keypoints, np.ones(len(fb))].astype(float)
    L = A @ F.T  # lines in b
    d = np.abs(L @ B.T) / np.hypot(L[:, 0], L[:, 1])[:, None]
    sim = fa.descriptors @ fb.descriptors.T
    sim = np.where(d < band, sim, -np.inf)
    bi = sim.argmax(1)
    ai = sim.argmax(0)
    ok = (ai[bi] == np.arange(len(fa))) & np.isfinite(sim[np.arange(len(fa)), bi])
    g = np.stack([np.arange(len(fa))[ok], bi[ok]], 1)
    allm = np.unique(np.concatenate([m, g]), axis=0)
    y1 = fa.keypoints[allm[:, 0]].astype(float)
    y2 = fb.keypoints[allm[:, 1]].astype(float)
    est2 = geometry.estimate_relative_pose(y1, y2, ka, kb, threshold=1.0, max_iterations=10000)
    roe1 = metrics.rotation_error_deg(est2.pose.q, p["q"])
    dev = metrics.rotation_error_deg(est2.pose.q, est.pose.q)
    res.append((roe0, roe1))
    print(
        p["id_a"],
        p["id_b"],
        est.num_inliers,
        f"{roe0:.3f}",
        len(g),
        est2.num_inliers,
        f"{roe1:.3f}",
        f"dev {dev:.2f}",
        flush=True,
    )
r = np.array(res)
print("median before", np.median(r[:, 0]), "after", np.median(r[:, 1]), "n", len(r))
