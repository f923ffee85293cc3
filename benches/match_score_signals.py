"""Per-pair signals of LighterGlue matches, and the sweep that chose two-stage's
``--min-match-score`` (docs/RESULTS.md, "LighterGlue's score in the decision").

    .venv/bin/python benches/match_score_signals.py --out runs/match_score/signals.json \\
        --sets vflat-dtu49=synth:dtu49:301:flat,vflat-free=synth:free:302:flat,\\
    vflat-ring=synth:ring:303:flat,vflat-forward=synth:forward:304:flat,\\
    vflat-handheld=synth:handheld:305:flat,vtex-dtu49=synth:dtu49:101:tex,\\
    vtex-free=synth:free:201:tex,vtex-forward=synth:forward:202:tex,\\
    vtex-handheld=synth:handheld:203:tex
    .venv/bin/python benches/match_score_signals.py --out runs/match_score/signals.json --sweep

A set is ``NAME=PAIRS.json`` (a pair list with K, its first 40 pairs) or
``NAME=synth:RIG:SEED:tex|flat`` (a 640x480 scan rendered by ``relpose synth``, textured or
without texture, 40 pairs evenly drawn from those with frustum overlap >= 0.5). For each pair:
XFeat features (4096 keypoints, ``relpose.features``), the CNN's pose (``relpose.Estimator``),
and for the best 1024 and all 4096 keypoints LighterGlue's matches (the embedded graph
through onnxruntime, ``features_export.run_lighterglue``) solved by the core's LO-RANSAC
(``geometry.estimate_relative_pose``, 1 px, at most 10 000 samples): matches, inliers, the
inliers' mean LighterGlue probability, their coverage (the smaller over the two images of the
share of an 8x8 grid's cells holding one), ROE. Sets already in OUT are kept (the run can be
resumed). ``--sweep`` then simulates the decision on the sets whose name starts with ``v``
(the validation scans): the first matching, the second one when the first has fewer than 30
inliers (or, with the score as a trigger, a mean probability under the threshold), the
matches' pose when it has 30 inliers and a mean probability at or above the threshold, else
the CNN's; it prints the share under 10 degrees ROE per scan and on average for each
threshold, then the same for the inlier count below which the first matching is matched
again (at the default score test). CNN-guided re-matching is not simulated (the CLI run through benches/two_stage.py
is the check of the chosen rule).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
CLI = REPO / "target" / "release" / "relpose"


def coverage(pts: np.ndarray, size: tuple[int, int], cells: int = 8) -> float:
    """The share of a cells x cells grid over the image holding at least one of `pts`."""
    if len(pts) == 0:
        return 0.0
    w, h = size
    cx = np.clip((pts[:, 0] / w * cells).astype(int), 0, cells - 1)
    cy = np.clip((pts[:, 1] / h * cells).astype(int), 0, cells - 1)
    return len(set(zip(cx.tolist(), cy.tolist(), strict=True))) / (cells * cells)


def pairs_of(spec: str, scans: Path) -> list[dict[str, Any]]:
    if not spec.startswith("synth:"):
        return json.loads(Path(spec).read_text())[:40]
    _, rig, seed, kind = spec.split(":")
    scan = scans / f"{rig}_{seed}_{kind}"
    if not (scan / "Rectified").exists():
        cmd = [str(CLI), "synth", "--out", str(scan), "--rig", rig, "--size", "640x480"]
        cmd += ["--seed", seed, "--noise"] + (["--textureless"] if kind == "flat" else [])
        subprocess.run(cmd, check=True, capture_output=True)
    every = scan / "all_pairs.json"
    cmd = [str(CLI), "pairs", "--dtu", str(scan / "Rectified" / "scan1"), "--min-overlap", "0.5"]
    subprocess.run([*cmd, "--out", str(every)], check=True, capture_output=True)
    pairs = json.loads(every.read_text())
    keep = np.linspace(0, len(pairs) - 1, min(40, len(pairs))).round().astype(int)
    return [pairs[i] for i in keep]


def collect(out: Path, sets: list[str]) -> None:
    import onnxruntime as ort

    import relpose
    from relpose import features, geometry, metrics
    from relpose import features_export as fe

    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = 2, 1
    graph = str(REPO / "models" / "xfeat" / "lighterglue.onnx")
    lg = ort.InferenceSession(graph, so, providers=["CPUExecutionProvider"])
    xfeat = features.XFeat(top_k=4096, threads=2)
    cnn = relpose.Estimator(threads=2, method="cnn")

    def solve(fa: Any, fb: Any, n: int, p: dict[str, Any], prior: Any) -> dict[str, Any]:
        ka, kb = fa.keypoints[:n], fb.keypoints[:n]
        m, s = fe.run_lighterglue(
            lg, ka, kb, fa.descriptors[:n], fb.descriptors[:n], fa.image_size, fb.image_size
        )
        r: dict[str, Any] = {"matches": len(m), "inliers": 0, "roe": 180.0}
        if len(m) < 5:
            return r
        x1, x2 = ka[m[:, 0]].astype(float), kb[m[:, 1]].astype(float)
        k_a, k_b = np.reshape(p["k_a"], (3, 3)), np.reshape(p["k_b"], (3, 3))
        try:
            est = geometry.estimate_relative_pose(
                x1, x2, k_a, k_b, threshold=1.0, scores=s, max_iterations=10000
            )
        except Exception:  # no pose: counted as 180 degrees, no signals
            return r
        inl = est.inliers
        r.update(
            inliers=int(inl.sum()),
            roe=metrics.rotation_error_deg(est.pose.q, p["q"]),
            score_inl=float(s[inl].mean()) if inl.any() else 0.0,
            cov=min(coverage(x1[inl], fa.image_size), coverage(x2[inl], fb.image_size)),
            cnn_dev=metrics.rotation_error_deg(est.pose.q, prior.q),
        )
        return r

    rows = json.loads(out.read_text()) if out.exists() else []
    done = {r["set"] for r in rows}
    for arg in sets:
        name, spec = arg.split("=", 1)
        if name in done:
            continue
        pairs = pairs_of(spec, out.parent / "scans")
        cache: dict[str, Any] = {}
        for p in pairs:
            for key in ("image_a", "image_b"):
                if p[key] not in cache:
                    cache[p[key]] = xfeat.detect(p[key])
        priors = cnn.estimate_batch([(p["image_a"], p["image_b"]) for p in pairs])
        for p, prior in zip(pairs, priors, strict=True):
            fa, fb = cache[p["image_a"]], cache[p["image_b"]]
            rows.append(
                {
                    "set": name,
                    "a": p["id_a"],
                    "b": p["id_b"],
                    "cnn_roe": metrics.rotation_error_deg(prior.q, p["q"]),
                    "k1024": solve(fa, fb, 1024, p, prior),
                    "k4096": solve(fa, fb, 4096, p, prior),
                }
            )
        out.write_text(json.dumps(rows, indent=1))
        print(name, "done", flush=True)


def sweep(out: Path) -> None:
    rows = json.loads(out.read_text())
    val = [s for s in dict.fromkeys(r["set"] for r in rows) if s.startswith("v")]

    def trusted(d: dict[str, Any], smin: float) -> bool:
        return d["inliers"] >= 30 and d.get("score_inl", 0.0) >= smin

    def second(r: dict[str, Any], smin: float, score_triggers: bool, bar: int) -> bool:
        a = r["k1024"]
        return a["inliers"] < bar or (score_triggers and a.get("score_inl", 0.0) < smin)

    def roe(r: dict[str, Any], smin: float, score_triggers: bool, bar: int = 30) -> float:
        a = r["k1024"]
        d = a
        if second(r, smin, score_triggers, bar):
            b = r["k4096"]

            def key(x: dict[str, Any]) -> tuple[bool, int]:
                return (trusted(x, 0.0) and x.get("score_inl", 0.0) >= smin, x["inliers"])

            d = b if key(b) > key(a) else a
        return d["roe"] if trusted(d, smin) else r["cnn_roe"]

    def line(label: str, fn: Any) -> None:
        shares = [np.mean([fn(r) < 10 for r in rows if r["set"] == s]) for s in val]
        cells = " ".join(f"{s}:{x:4.0%}" for s, x in zip(val, shares, strict=True))
        print(f"{label:28s} {cells} | mean {np.mean(shares):.1%}")

    line("cnn", lambda r: r["cnn_roe"])
    for smin in np.arange(0.0, 0.66, 0.05):
        for triggers in (False, True):
            label = f"score >= {smin:.2f}" + (" (+trigger)" if triggers else "")
            line(label, lambda r, s=smin, t=triggers: roe(r, s, t))
    # the inlier count below which the first matching is matched again (30, the default),
    # at the default score test (0.4, also a trigger), with the share of pairs matched twice
    for bar in (30, 50, 75, 100, 150, 200, 300):
        twice = np.mean([second(r, 0.4, True, bar) for r in rows if r["set"] in val])
        line(f"again below {bar} ({twice:.0%} twice)", lambda r, b=bar: roe(r, 0.4, True, b))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="the signals (JSON)")
    parser.add_argument("--sets", default="", help="comma list of NAME=SPEC (see above)")
    parser.add_argument("--sweep", action="store_true", help="simulate the thresholds")
    args = parser.parse_args(argv)
    if args.sets:
        if not CLI.is_file():
            print(f"needs {CLI} (cargo build --release)", file=sys.stderr)
            return 2
        args.out.parent.mkdir(parents=True, exist_ok=True)
        collect(args.out, [s for s in args.sets.split(",") if s])
    if args.sweep:
        sweep(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
