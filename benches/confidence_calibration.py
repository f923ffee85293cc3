"""Calibration of ``confidence``: the probability that a pose is within 10 degrees (max of ROE
and RTE), fitted and measured with every scene held out whole.

    .venv/bin/python benches/confidence_calibration.py --runs runs/calib            # measure
    .venv/bin/python benches/confidence_calibration.py --runs runs/calib \\
        --fit crates/relpose-core/src/pipeline/confidence_fit.rs                    # refit

Scenes: every real scene of ../shared/data (DTU scan 24, the Middlebury dino, whose ring and
hemisphere are held out together, Strecha fountain-P11 and castle-P30, the hand-held beer
video) and three random worlds of each synthetic rig rendered by ``relpose synth`` (a
free-flying rig, a car driving forward, a hand-held walk, a textureless cap of views). Each
scene gives up to ``--pairs`` pairs (drawn with a fixed seed from its pairs with frustum
overlap >= 0.3), run by ``relpose infer --pairs`` (default method, two-stage) with the pair
list's K and again without any K. Records are kept in ``--runs``, so a rerun only evaluates
(delete a scene's files to run it again).

The model is a logistic regression of "within 10 degrees" on what each record says about its
pose: for a pose from matches, the log of its inliers, the inlier ratio, LighterGlue's mean
probability over the inliers, whether K was known, the degeneracy, and (two-stage) the angle
to the CNN's rotation; the CNN's poses get a model of their own (whether K was known). The
``features`` method, which has no CNN, uses a second fit of the same records without the
CNN's angle. Pure rotations keep their cap (their translation is arbitrary). The shipped CNN
was fine-tuned on half of the views of every real scene here, so the CNN's own poses are
modelled from the synthetic scenes only (rendered anew, never trained on).

Printed: per scene, held out of the fit (leave one scene out: both its runs, with and without
K, and the other views of its object), the pairs, the share within 10 degrees, the expected
calibration error (ECE, 10 bins) and the share of poses with confidence >= 0.8 that are more
than 10 degrees off, for the confidence before this model (inliers / (inliers + 25), 0 for the
CNN's pose) and for the held-out fit, and the AUC@10 and AUC@20 of the records' poses; then the
pooled reliability table. With ``--hold-out rig`` every world of a synthetic rig is held out
together.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import textwrap
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path

import numpy as np

from relpose.report import summarise

REPO = Path(__file__).resolve().parent.parent
CLI = REPO / "target" / "release" / "relpose"
"""The binary that runs the scenes (``--cli`` another, to compare builds on the same pairs)."""
SHARED = REPO.parent / "shared" / "data"
THRESHOLD_DEG = 10.0
L2 = 1.0
"""Ridge penalty of the fit (on standardised features, not on the intercept)."""


@dataclass(frozen=True)
class Scene:
    name: str
    pairs_args: list[str]
    """`relpose pairs` arguments (the dataset); synthetic scenes render first."""
    synth_args: list[str] | None = None
    group: str | None = None
    """The scene it belongs to where that is not itself (views of one object held out
    together)."""

    def held_out_as(self, unit: str) -> str:
        """What is held out with it: its scene (`scene`), or with `rig` every world of its
        synthetic rig too (a stricter test: no scene of the same kind in the fit)."""
        scene = self.group or self.name
        if unit == "rig" and self.synth_args is not None:
            return self.synth_args[self.synth_args.index("--rig") + 1]
        return scene


def scenes(runs: Path) -> list[Scene]:
    synth = runs / "synth"

    def rendered(name: str, seed: int, *extra: str) -> Scene:
        rig = name.removeprefix("synth_").split("_")[0]
        return Scene(
            name,
            ["--dtu", str(synth / name.removeprefix("synth_") / "Rectified" / "scan1")],
            ["--rig", rig, "--seed", str(seed), "--noise", "--size", "640x480", *extra],
        )

    return [
        Scene("dtu_scan24", [str(SHARED / "dtu_scan24_384" / "scan24_par.txt")]),
        # the ring and the hemisphere are views of one object: one scene, held out together
        Scene("dino_ring", [str(SHARED / "dino_sparse_ring" / "dinoSR_par.txt")], group="dino"),
        Scene("dino_hemisphere", [str(SHARED / "middlebury_dino" / "dino_par.txt")], group="dino"),
        Scene("fountain", [str(SHARED / "strecha" / "fountain-P11")]),
        Scene("castle", [str(SHARED / "strecha" / "castle-P30")]),
        Scene("beer_handheld", ["--colmap", str(SHARED / "beer_colmap")]),
        # three random worlds of each synthetic rig: each its own scene
        rendered("synth_free", 301),
        rendered("synth_free_b", 311),
        rendered("synth_free_c", 321),
        rendered("synth_forward", 302),
        rendered("synth_forward_b", 312),
        rendered("synth_forward_c", 322),
        rendered("synth_handheld", 303),
        rendered("synth_handheld_b", 313),
        rendered("synth_handheld_c", 323),
        rendered("synth_cap_flat", 304, "--textureless"),
        rendered("synth_cap_flat_b", 314, "--textureless"),
        rendered("synth_cap_flat_c", 324, "--textureless"),
    ]


def run(args: list[str]) -> None:
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: {done.stderr.strip()}")


def collect(
    scene: Scene, runs: Path, n_pairs: int, cli: Path = CLI
) -> list[tuple[str, list[dict]]]:
    """The records of the scene's two runs (with K, without K), run where missing."""
    out = runs / scene.name
    out.mkdir(parents=True, exist_ok=True)
    if scene.synth_args is not None:
        folder = runs / "synth" / scene.name.removeprefix("synth_")
        if not (folder / "Rectified").is_dir():
            run([str(cli), "synth", "--out", str(folder), "--force", *scene.synth_args])
    pairs_file = out / "pairs.json"
    if not pairs_file.exists():
        every = out / "all_pairs.json"
        run([str(cli), "pairs", *scene.pairs_args, "--min-overlap", "0.3", "--out", str(every)])
        pairs = json.loads(every.read_text())
        rng = np.random.default_rng(7)
        keep = sorted(rng.permutation(len(pairs))[:n_pairs].tolist())
        pairs_file.write_text(json.dumps([pairs[i] for i in keep]))
    pairs = json.loads(pairs_file.read_text())
    no_k = out / "pairs_no_k.json"
    if not no_k.exists():
        no_k.write_text(
            json.dumps([{k: v for k, v in p.items() if k not in ("k_a", "k_b")} for p in pairs])
        )
    results = []
    for variant, lst in (("k", pairs_file), ("no_k", no_k)):
        est = out / f"estimates_{variant}.json"
        if not est.exists():
            run([str(cli), "infer", "--pairs", str(lst), "--no-exif", "--out", str(est)])
        results.append((variant, json.loads(est.read_text())))
    return results


def collect_cnn(scene: Scene, runs: Path, cli: Path = CLI) -> list[dict]:
    """The records of `--method cnn` on the scene's pairs (with K; the CNN takes none), run
    where missing (after :func:`collect`, which draws the pairs)."""
    out = runs / scene.name / "estimates_cnn.json"
    if not out.exists():
        lst = runs / scene.name / "pairs.json"
        run([str(cli), "infer", "--pairs", str(lst), "--method", "cnn", "--out", str(out)])
    return json.loads(out.read_text())


# --- the model ---

MATCH_FEATURES = [
    "log_inliers",
    "inlier_ratio",
    "match_score",
    "k_unknown",
    "focal_unknown",
    "planar",
    "cnn_far",
    "log_parallax",
    "log_rotation_sigma",
    "log_translation_sigma",
]
"""Inputs of a pose from matches, in the order of the fitted weights (docs/FORMATS.md's record
fields): ln(inliers), inliers / matches, LighterGlue's mean probability (0.5 without), K
unknown (intrinsics shared_focal, prior_focal or cnn_focal), degeneracy focal_unknown, planar,
min(cnn_deg, 45) / 15 (0 without a CNN), ln(max(parallax_deg, 0.01)) (0 without) and ln of
rotation_sigma_deg and translation_sigma_deg (at least 0.001; 0 without)."""

UNKNOWN_K = ("shared_focal", "prior_focal", "cnn_focal")


def match_features(r: dict, with_cnn: bool) -> list[float]:
    inliers = max(1, int(r.get("inliers") or 0))
    matches = max(inliers, int(r.get("matches") or inliers))
    score = r.get("match_score")
    cnn = r.get("cnn_deg") if with_cnn else None
    return [
        math.log(inliers),
        inliers / matches,
        0.5 if score is None else float(score),
        float(r.get("intrinsics") in UNKNOWN_K),
        float(r.get("degeneracy") == "focal_unknown"),
        float(r.get("degeneracy") == "planar"),
        0.0 if cnn is None else min(float(cnn), 45.0) / 15.0,
        0.0 if r.get("parallax_deg") is None else math.log(max(float(r["parallax_deg"]), 0.01)),
        *(
            0.0 if r.get(k) is None else math.log(max(float(r[k]), 0.001))
            for k in ("rotation_sigma_deg", "translation_sigma_deg")
        ),
    ]


def cnn_features(r: dict) -> list[float]:
    """Whether the pair had no K (the CNN's records say intrinsics none either way)."""
    return [float(r["_variant"] == "no_k")]


def correct(r: dict) -> bool:
    return (not r["failed"]) and max(r["roe_deg"], r["rte_deg"]) <= THRESHOLD_DEG


def fit_logistic(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ridge logistic regression by Newton's method on standardised columns: (weights on the
    raw features, intercept first; the means; the scales)."""
    mean = x.mean(axis=0) if len(x) else np.zeros(x.shape[1])
    scale = x.std(axis=0) if len(x) else np.ones(x.shape[1])
    scale[scale < 1e-9] = 1.0
    z = np.hstack([np.ones((len(x), 1)), (x - mean) / scale])
    w = np.zeros(z.shape[1])
    penalty = np.full(z.shape[1], L2)
    penalty[0] = 1e-6
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-(z @ w)))
        grad = z.T @ (p - y) + penalty * w
        hess = (z * (p * (1 - p))[:, None]).T @ z + np.diag(penalty)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-10:
            break
    # back to raw features: w0 + sum w_i (x_i - m_i) / s_i
    raw = w[1:] / scale
    return np.concatenate([[w[0] - np.sum(raw * mean)], raw]), mean, scale


def sigmoid(v: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-v))


@dataclass
class Model:
    with_cnn: np.ndarray
    without_cnn: np.ndarray
    cnn: np.ndarray
    cnn_method: np.ndarray = field(default_factory=lambda: np.zeros(1))
    """`--method cnn`: the intercept alone (the log-odds of its share right on scenes the CNN
    never saw)."""

    def predict(self, r: dict) -> float:
        if str(r.get("method", "")).startswith("cnn"):
            return float(sigmoid(self.cnn_method[0]))
        if r.get("source") == "cnn":
            x = np.array([1.0, *cnn_features(r)])
            return float(sigmoid(x @ self.cnn))
        with_cnn = r.get("cnn_deg") is not None
        w = self.with_cnn if with_cnn else self.without_cnn
        x = np.array([1.0, *match_features(r, with_cnn)])
        p = float(sigmoid(x @ w))
        if r.get("degeneracy") == "pure_rotation":
            p = min(p, 0.05)
        return p


def fit(records: list[dict]) -> Model:
    ok = [r for r in records if not r["failed"]]
    matched = [r for r in ok if r.get("source") == "matches"]
    # The shipped CNN was fine-tuned on half of the views of every real scene here: how often
    # its pose is right is learnt from the synthetic scenes only, which it never saw.
    cnn = [r for r in ok if r.get("source") == "cnn" and r["_scene"].startswith("synth_")]
    y_m = np.array([correct(r) for r in matched], dtype=float)
    x_with = np.array([match_features(r, True) for r in matched])
    cnn_column = MATCH_FEATURES.index("cnn_far")
    x_without = np.delete(np.array([match_features(r, False) for r in matched]), cnn_column, 1)
    w_with, _, _ = fit_logistic(x_with, y_m)
    w_without, _, _ = fit_logistic(x_without, y_m)
    w_cnn, _, _ = fit_logistic(
        np.array([cnn_features(r) for r in cnn]).reshape(len(cnn), 1),
        np.array([correct(r) for r in cnn], dtype=float),
    )
    # (the unused cnn_far weight put back as 0, so that both weight vectors read the same inputs)
    return Model(w_with, np.insert(w_without, cnn_column + 1, 0.0), w_cnn)


def fit_cnn_method(records: list[dict]) -> np.ndarray:
    """The intercept of `--method cnn`'s confidence: the log-odds of its share within 10
    degrees on the synthetic scenes among `records` (the shipped CNN was fine-tuned on half of
    the views of every real scene here), that share kept within [0.5, n - 0.5] / n."""
    synth = [r for r in records if r["_scene"].startswith("synth_") and not r["failed"]]
    n = max(len(synth), 1)
    share = min(max(sum(correct(r) for r in synth), 0.5), n - 0.5) / n
    return np.array([math.log(share / (1.0 - share))])


# --- measures ---


def aucs(records: list[dict]) -> tuple[float, float]:
    """AUC@10 and AUC@20 (percent) of the records' pose error max(ROE, RTE), failures at 180
    degrees: the core's, as `relpose eval`'s summary gives them."""
    summary = summarise(records)
    return summary["auc_10"] * 100, summary["auc_20"] * 100


def ece(p: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    total = 0.0
    for b in range(bins):
        m = idx == b
        if m.any():
            total += m.sum() / len(p) * abs(p[m].mean() - y[m].mean())
    return total


def wrong_above(p: np.ndarray, y: np.ndarray, at: float = 0.8) -> tuple[float, int]:
    m = p >= at
    return (float((~y[m].astype(bool)).mean()) if m.any() else float("nan")), int(m.sum())


def reliability(p: np.ndarray, y: np.ndarray, bins: int = 10) -> list[tuple[str, int, float]]:
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    rows = []
    for b in range(bins):
        m = idx == b
        if m.any():
            rows.append((f"{edges[b]:.1f}-{edges[b + 1]:.1f}", int(m.sum()), float(y[m].mean())))
    return rows


def rust_fit(model: Model, data: dict[str, list[dict]]) -> str:
    """The fitted weights as the core's `pipeline/confidence_fit.rs`."""

    def array(name: str, doc: str, w: np.ndarray) -> str:
        values = "".join(f"    {v:.6},\n" for v in w)
        return f"/// {doc}\npub const {name}: [f64; {len(w)}] = [\n{values}];\n"

    records = sum(len(v) for v in data.values())
    about = (
        "Written by benches/confidence_calibration.py --fit (do not edit): the logistic "
        "weights of [`super::confidence`], intercept first, fitted on the records of these "
        f"scenes ({records} records, {date.today()}): {', '.join(sorted(data))}."
    )
    header = "".join(f"//! {line}\n" for line in textwrap.wrap(about, 94))
    return (
        header
        + "\n"
        + array(
            "WITH_CNN",
            "A pose from matches with the CNN's at hand (two-stage): MATCH_FEATURES.",
            model.with_cnn,
        )
        + array(
            "WITHOUT_CNN",
            "A pose from matches without a CNN (features): MATCH_FEATURES, `cnn_far` unused.",
            model.without_cnn,
        )
        + array("CNN", "The CNN's pose: whether K was unknown.", model.cnn)
        + array("CNN_METHOD", "A pose of `--method cnn`: the intercept alone.", model.cnn_method)
    )


def before(r: dict) -> float:
    """The confidence relpose gave until 22 Dec 2026: inliers / (inliers + 25) for a pose
    from matches, 0 for the CNN's."""
    if r["failed"] or r.get("source") != "matches":
        return 0.0
    n = float(r.get("inliers") or 0)
    return n / (n + 25.0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "calib")
    ap.add_argument("--pairs", type=int, default=80, help="pairs per scene (default 80)")
    ap.add_argument("--fit", type=Path, help="write the model fitted on every scene here")
    ap.add_argument("--only", nargs="*", help="scene names to run (default: all)")
    ap.add_argument("--cli", type=Path, default=CLI, help=f"the relpose binary (default {CLI})")
    ap.add_argument(
        "--hold-out",
        choices=["scene", "rig"],
        default="scene",
        help="held out of each fit: the scene (default), or every world of a synthetic rig",
    )
    args = ap.parse_args()
    if not args.cli.exists():
        print(f"build the CLI first: {args.cli} is missing", file=sys.stderr)
        return 1
    data: dict[str, list[dict]] = {}
    cnn_data: dict[str, list[dict]] = {}
    group_of: dict[str, str] = {}
    for scene in scenes(args.runs):
        if args.only and scene.name not in args.only:
            continue
        try:
            runs = collect(scene, args.runs, args.pairs, args.cli)
            cnn_runs = collect_cnn(scene, args.runs, args.cli)
        except (RuntimeError, OSError) as e:
            print(f"{scene.name}: skipped ({e})", file=sys.stderr)
            continue
        data[scene.name] = [
            {**r, "_variant": variant, "_scene": scene.name}
            for variant, recs in runs
            for r in recs
            if r.get("roe_deg") is not None
        ]
        cnn_data[scene.name] = [
            {**r, "_variant": "cnn", "_scene": scene.name}
            for r in cnn_runs
            if r.get("roe_deg") is not None
        ]
        group_of[scene.name] = scene.held_out_as(args.hold_out)
        print(f"{scene.name}: {len(data[scene.name])} records", file=sys.stderr)
    if len(set(group_of.values())) < 2:
        print("need at least two scenes", file=sys.stderr)
        return 1
    print(
        f"confidence calibration, {date.today()}, threshold {THRESHOLD_DEG} deg, two-stage, "
        f"held out: {args.hold_out}"
    )
    print(
        f"{'held-out scene':<16} {'n':>4} {'right':>6} | {'ECE before':>10} {'>=0.8 wrong':>13} "
        f"| {'ECE fit':>7} {'>=0.8 wrong':>13} | AUC@10 AUC@20"
    )
    pooled_now, pooled_fit, pooled_y = [], [], []
    eces: list[tuple[float, float]] = []
    for name, recs in data.items():
        held_out = group_of[name]
        model = fit([r for other, rs in data.items() if group_of[other] != held_out for r in rs])
        y = np.array([correct(r) for r in recs], dtype=float)
        now = np.array([before(r) for r in recs])
        new = np.array([0.0 if r["failed"] else model.predict(r) for r in recs])
        pooled_now.append(now)
        pooled_fit.append(new)
        pooled_y.append(y)
        wn, nn = wrong_above(now, y)
        wf, nf = wrong_above(new, y)
        eces.append((ece(now, y), ece(new, y)))
        a10, a20 = aucs(recs)
        print(
            f"{name:<16} {len(recs):>4} {y.mean():>6.2f} | {ece(now, y):>10.3f} "
            f"{wn:>6.1%} ({nn:>4}) | {ece(new, y):>7.3f} {wf:>6.1%} ({nf:>4}) | "
            f"{a10:>6.1f} {a20:>6.1f}"
        )
    now, new, y = (np.concatenate(v) for v in (pooled_now, pooled_fit, pooled_y))
    wn, nn = wrong_above(now, y)
    wf, nf = wrong_above(new, y)
    a10, a20 = aucs([r for rs in data.values() for r in rs])
    print(
        f"{'pooled':<16} {len(y):>4} {y.mean():>6.2f} | {ece(now, y):>10.3f} {wn:>6.1%} "
        f"({nn:>4}) | {ece(new, y):>7.3f} {wf:>6.1%} ({nf:>4}) | {a10:>6.1f} {a20:>6.1f}"
    )
    mean_before, mean_fit = np.mean(eces, axis=0)
    print(f"{'mean scene ECE':<28} | {mean_before:>10.3f} {'':>13} | {mean_fit:>7.3f}")
    print("\nreliability, pooled held-out predictions (bin: poses, share within 10 deg)")
    print(f"{'confidence':<10} {'before n':>8} {'right':>6} | {'fit n':>6} {'right':>6}")
    a = dict((b, (n, r)) for b, n, r in reliability(now, y))
    b_ = dict((b, (n, r)) for b, n, r in reliability(new, y))
    for bin_ in sorted(set(a) | set(b_)):
        na, ra = a.get(bin_, (0, float("nan")))
        nb, rb = b_.get(bin_, (0, float("nan")))
        print(f"{bin_:<10} {na:>8} {ra:>6.2f} | {nb:>6} {rb:>6.2f}")
    # `--method cnn`: a constant per fit, measured on the synthetic scenes held out of it
    cnn_p, cnn_y = [], []
    for name, recs in cnn_data.items():
        if not name.startswith("synth_"):
            continue
        held_out = group_of[name]
        w = fit_cnn_method(
            [r for other, rs in cnn_data.items() if group_of[other] != held_out for r in rs]
        )
        cnn_p.append(np.full(len(recs), float(sigmoid(w[0]))))
        cnn_y.append(np.array([correct(r) for r in recs], dtype=float))
    if cnn_p:
        p, y = np.concatenate(cnn_p), np.concatenate(cnn_y)
        real = [r for name, rs in cnn_data.items() if not name.startswith("synth_") for r in rs]
        print(
            f"\n--method cnn, synthetic scenes held out: {len(y)} poses, right {y.mean():.3f}, "
            f"confidence {p.min():.3f}-{p.max():.3f}, ECE {ece(p, y):.3f}; the real scenes "
            f"(half of whose views the CNN was fine-tuned on): {len(real)} poses, right "
            f"{np.mean([correct(r) for r in real]):.3f}"
        )
    if args.fit:
        model = fit([r for rs in data.values() for r in rs])
        model.cnn_method = fit_cnn_method([r for rs in cnn_data.values() for r in rs])
        args.fit.write_text(rust_fit(model, data))
        # in the house layout (rustfmt.toml), as `make lint` checks
        subprocess.run(["rustfmt", "--edition", "2024", str(args.fit)], check=False)
        print(f"\nwrote {args.fit}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
