"""Times the core's robust relative pose (through the Python binding, GIL released, one
thread) against PoseLib 2.0.5 on identical synthetic correspondences, in one run.

Both get the same pixels, intrinsics, 1 px threshold and PoseLib's default RANSAC settings
(success probability 0.9999, 1000 to 100000 iterations, x3 dynamic multiplier), so the
ratio compares implementations. Each case repeats over several scenes and seeds; the median
time per call and the median rotation/translation errors are printed.

    .venv/bin/python benches/geometry_vs_poselib.py [--repeats 10]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import poselib

from relpose import geometry

WIDTH, HEIGHT = 640, 480


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def scene(rng: np.random.Generator, n: int, outliers: float, noise: float = 0.5) -> dict:
    """An orbit of 10-60 degrees about a scene 4-8 m away, 500-1500 px focal, 640x480."""
    f = rng.uniform(500, 1500)
    k = np.array([[f, 0, 320.0], [0, f, 240.0], [0, 0, 1]])
    depth = rng.uniform(4, 8)
    target = np.array([0, 0, depth])
    orbit = rotation(rng.normal(size=3), np.radians(rng.uniform(10, 60)))
    r = orbit.T
    t = -r @ (target + orbit @ (-target))
    x1, x2 = [], []
    k_inv = np.linalg.inv(k)
    while len(x1) < n:
        u = np.array([rng.uniform(0, WIDTH), rng.uniform(0, HEIGHT), 1.0])
        q = r @ (k_inv @ u * rng.uniform(depth - 2, depth + 2)) + t
        v = k @ q
        v = v[:2] / v[2]
        if q[2] > 0 and 0 <= v[0] < WIDTH and 0 <= v[1] < HEIGHT:
            x1.append(u[:2])
            x2.append(v)
    x1, x2 = np.array(x1), np.array(x2)
    bad = rng.random(n) < outliers
    x2[bad] = rng.uniform([0, 0], [WIDTH, HEIGHT], size=(int(bad.sum()), 2))
    x1 += rng.normal(scale=noise, size=x1.shape)
    x2 += rng.normal(scale=noise, size=x2.shape)
    return {"x1": x1, "x2": x2, "k": k, "R": r, "t": t / np.linalg.norm(t)}


def errors(r: np.ndarray, t: np.ndarray, s: dict) -> tuple[float, float]:
    roe = np.degrees(np.arccos(np.clip((np.trace(r @ s["R"].T) - 1) / 2, -1, 1)))
    rte = np.degrees(np.arccos(np.clip(t / np.linalg.norm(t) @ s["t"], -1, 1)))
    return float(roe), float(rte)


def run_poselib(s: dict, seed: int) -> tuple[np.ndarray, np.ndarray]:
    cam = {
        "model": "PINHOLE",
        "width": WIDTH,
        "height": HEIGHT,
        "params": [s["k"][0, 0], s["k"][1, 1], s["k"][0, 2], s["k"][1, 2]],
    }
    pose, _ = poselib.estimate_relative_pose(
        s["x1"], s["x2"], cam, cam, {"max_epipolar_error": 1.0, "seed": seed}, {}
    )
    return np.asarray(pose.R), np.asarray(pose.t)


def run_ours(s: dict, seed: int) -> tuple[np.ndarray, np.ndarray]:
    est = geometry.estimate_relative_pose(
        s["x1"], s["x2"], s["k"], s["k"], threshold=1.0, seed=seed
    )
    return est.pose.R, est.pose.t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10, help="scenes per case")
    args = parser.parse_args()
    print(
        f"{platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(f"poselib {poselib.__version__}")
    print(
        "| matches | outliers | PoseLib ms | relpose ms | PoseLib / relpose | ROE med (P / r) | RTE med (P / r) |"
    )
    print("| ---: | ---: | ---: | ---: | ---: | --- | --- |")
    for n, outliers in [(2000, 0.5), (500, 0.3), (5000, 0.5), (1000, 0.8)]:
        rng = np.random.default_rng(n + int(outliers * 100))
        times = {"poselib": [], "relpose": []}
        errs = {"poselib": [], "relpose": []}
        for rep in range(args.repeats):
            s = scene(rng, n, outliers)
            # Alternate the order so that neither gets a systematically warmer cache.
            order = [("poselib", run_poselib), ("relpose", run_ours)]
            for name, fn in order if rep % 2 == 0 else order[::-1]:
                start = time.perf_counter()
                r, t = fn(s, rep)
                times[name].append(time.perf_counter() - start)
                errs[name].append(errors(r, t, s))
        tp, tr = np.median(times["poselib"]) * 1e3, np.median(times["relpose"]) * 1e3
        ep, er = np.median(errs["poselib"], axis=0), np.median(errs["relpose"], axis=0)
        print(
            f"| {n} | {outliers:.0%} | {tp:.2f} | {tr:.2f} | {tp / tr:.2f}x "
            f"| {ep[0]:.3f} / {er[0]:.3f} | {ep[1]:.3f} / {er[1]:.3f} |"
        )


if __name__ == "__main__":
    main()
