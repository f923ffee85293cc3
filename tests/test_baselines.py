"""Tests of relpose.baselines and relpose.report (CPU, a few seconds)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from relpose import datasets, metrics
from relpose.baselines import (
    Estimate,
    EvalSize,
    estimator,
    load_image,
    quaternion_from_matrix,
    resize_view,
)
from relpose.baselines.blind import image_blind
from relpose.baselines.hybrid import HybridRule, combine, fit_rule
from relpose.baselines.records import (
    read_estimates,
    read_estimates_csv,
    record,
    to_estimate,
    write_estimates,
    write_estimates_csv,
    write_pairs,
)

# The small real sets shipped in the repository (conftest's DATA).
DATA = Path(__file__).resolve().parent / "fixtures" / "data"


def _texture(seed: int, size: int = 1024) -> np.ndarray:
    """Multi-scale blob noise: plenty of SIFT/ORB keypoints."""
    rng = np.random.default_rng(seed)
    tex = np.zeros((size, size), np.float32)
    for cells, weight in ((16, 1.0), (64, 0.6), (256, 0.4)):
        noise = rng.random((cells, cells)).astype(np.float32)
        tex += weight * cv2.resize(noise, (size, size), interpolation=cv2.INTER_CUBIC)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return (255 * tex).astype(np.uint8)


def _render(
    r: np.ndarray, t: np.ndarray, k: np.ndarray, w: int, h: int, tex: np.ndarray
) -> np.ndarray:
    """A camera (x_cam = R x + t) viewing the textured ridge z = 4 + 0.5 |x| (texture on x, y)."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.linalg.solve(k, np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))
    d = r.T @ rays  # world directions
    c = -r.T @ t
    best = np.full(u.size, np.inf)
    for sign in (-1.0, 1.0):
        # z = 4 + 0.5 sign x along c + s d
        s = (4.0 + 0.5 * sign * c[0] - c[2]) / (d[2] - 0.5 * sign * d[0])
        x = c[0] + s * d[0]
        ok = (s > 0) & (np.sign(x) * sign >= 0)
        best = np.where(ok & (s < best), s, best)
    points = c[:, None] + best * d
    scale = tex.shape[0] / 8.0  # the texture covers x, y in [-4, 4]
    map_x = ((points[0] + 4.0) * scale).reshape(h, w).astype(np.float32)
    map_y = ((points[1] + 4.0) * scale).reshape(h, w).astype(np.float32)
    return cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


@pytest.fixture(scope="module")
def synthetic_pair() -> dict:
    k = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
    r_b, _ = cv2.Rodrigues(np.array([0.02, -0.15, 0.03]))
    t_b = np.array([0.6, -0.1, 0.1])
    tex = _texture(7)
    img_a = _render(np.eye(3), np.zeros(3), k, 320, 240, tex)
    img_b = _render(r_b, t_b, k, 320, 240, tex)
    # camera a is the world frame, so the relative pose is camera b's pose
    return {
        "img_a": img_a,
        "img_b": img_b,
        "k": k,
        "pair": {
            "id_a": "a",
            "id_b": "b",
            "image_a": None,
            "image_b": None,
            "size_a": [320, 240],
            "size_b": [320, 240],
            "k_a": k.ravel().tolist(),
            "k_b": k.ravel().tolist(),
            "q": quaternion_from_matrix(r_b).tolist(),
            "t": (t_b / np.linalg.norm(t_b)).tolist(),
        },
    }


# OpenCV's RANSAC has no final refinement; PoseLib and the core's solver (relpose) refine on
# the inliers.
@pytest.mark.parametrize(
    ("name", "max_roe", "max_rte"),
    [
        ("sift+5pt", 1.5, 6.0),
        ("sift+magsac", 1.5, 6.0),
        ("sift+poselib", 0.5, 1.5),
        ("orb+poselib", 0.5, 1.5),
        ("sift+relpose", 0.5, 1.5),
        ("orb+relpose", 0.5, 1.5),
    ],
)
def test_feature_methods_recover_a_known_relative_pose(
    synthetic_pair: dict, name: str, max_roe: float, max_rte: float
) -> None:
    s = synthetic_pair
    est = estimator(name).estimate(s["img_a"], s["img_b"], s["k"], s["k"])
    rec = record(name, s["pair"], est)
    assert not rec["failed"]
    assert rec["inliers"] >= 50
    assert rec["roe_deg"] < max_roe, rec
    assert rec["rte_deg"] < max_rte, rec
    assert est.q is not None and est.q[0] >= 0.0
    assert est.t is not None and abs(np.linalg.norm(est.t) - 1.0) < 1e-9


def test_resized_views_keep_the_pose_recoverable(synthetic_pair: dict) -> None:
    s = synthetic_pair
    img_a, k_a = resize_view(s["img_a"], s["k"], 227, 227)
    img_b, k_b = resize_view(s["img_b"], s["k"], 227, 227)
    assert img_a.shape == (227, 227)
    assert k_a[0, 0] == pytest.approx(300.0 * 227 / 320)
    assert k_a[1, 2] == pytest.approx(227 / 240 * 120.0 - 0.5)
    rec = record(
        "sift+poselib", s["pair"], estimator("sift+poselib").estimate(img_a, img_b, k_a, k_b)
    )
    assert rec["roe_deg"] < 2.0 and rec["rte_deg"] < 5.0, rec


def test_a_method_that_finds_nothing_fails_and_counts_as_180(synthetic_pair: dict) -> None:
    blank = np.full((240, 320), 128, np.uint8)
    s = synthetic_pair
    est = estimator("orb+5pt").estimate(blank, blank, s["k"], s["k"])
    assert est.failed and est.q is None and est.t is None
    rec = record("orb+5pt", s["pair"], est)
    assert rec["failed"] and rec["roe_deg"] == 180.0 and rec["rte_deg"] == 180.0
    assert rec["q"] is None and rec["t"] is None


def test_records_round_trip_through_json_and_csv(tmp_path: Path, synthetic_pair: dict) -> None:
    s = synthetic_pair
    ok = record(
        "sift+5pt",
        s["pair"],
        estimator("sift+5pt").estimate(s["img_a"], s["img_b"], s["k"], s["k"]),
    )
    bad = record("sift+5pt", s["pair"], Estimate.failure(3.5, inliers=0))
    write_estimates(tmp_path / "e.json", [ok, bad])
    assert read_estimates(tmp_path / "e.json") == [ok, bad]
    raw = json.loads((tmp_path / "e.json").read_text())
    assert set(raw[0]) == {
        "method",
        "id_a",
        "id_b",
        "image_a",
        "image_b",
        "q",
        "t",
        "q_gt",
        "t_gt",
        "roe_deg",
        "rte_deg",
        "failed",
        "inliers",
        "time_ms",
    }
    write_estimates_csv(tmp_path / "e.csv", [ok, bad])
    back = read_estimates_csv(tmp_path / "e.csv")
    assert back[1] == bad
    for key, value in ok.items():
        if isinstance(value, (list, float)):
            assert back[0][key] == pytest.approx(value)
        else:
            assert back[0][key] == value


def test_image_blind_is_identity_and_the_mean_direction() -> None:
    pairs = [{"t": [1.0, 0.0, 0.0]}, {"t": [0.0, 1.0, 0.0]}]
    est = image_blind(pairs)
    assert est.q is not None and est.t is not None
    np.testing.assert_allclose(est.q, [1, 0, 0, 0])
    np.testing.assert_allclose(est.t, [2**-0.5, 2**-0.5, 0.0])
    with pytest.raises(ValueError):
        image_blind([{"t": [1.0, 0.0, 0.0]}, {"t": [-1.0, 0.0, 0.0]}])


def _est(q: list[float], inliers: int | None, failed: bool = False) -> Estimate:
    if failed:
        return Estimate.failure(1.0, inliers)
    return Estimate(np.asarray(q, float), np.array([1.0, 0.0, 0.0]), inliers, False, 1.0)


def test_hybrid_rule_picks_the_classical_pose_when_its_inliers_are_strong() -> None:
    q_small = quaternion_from_matrix(cv2.Rodrigues(np.array([0.0, 0.1, 0.0]))[0]).tolist()
    q_far = quaternion_from_matrix(cv2.Rodrigues(np.array([0.0, 1.2, 0.0]))[0]).tolist()
    cnn = _est([1.0, 0.0, 0.0, 0.0], None)
    rule = HybridRule(min_inliers=50)
    assert rule.use_classical(_est(q_small, 400), cnn)
    assert not rule.use_classical(_est(q_small, 20), cnn)
    assert not rule.use_classical(_est(q_small, 400, failed=True), cnn)
    assert combine(rule, _est(q_small, 400), cnn).q == pytest.approx(q_small)
    assert combine(rule, _est(q_small, 20), cnn).q == pytest.approx(cnn.q)
    checked = HybridRule(min_inliers=50, max_disagreement_deg=30.0)
    assert checked.use_classical(_est(q_small, 400), cnn)  # 11.5 degrees from the CNN
    assert not checked.use_classical(_est(q_far, 400), cnn)  # 69 degrees: implausible


def test_fit_rule_prefers_the_threshold_that_separates_good_from_bad_classical_poses() -> None:
    # validation ROE: classical is right (1 deg) when inliers are many, wrong (90) when few; the CNN is always 15
    classical = [_est([1.0, 0, 0, 0], n) for n in (400, 300, 250, 12, 8, 25)]
    cnn = [_est([1.0, 0, 0, 0], None)] * 6
    fit = fit_rule(classical, cnn, [1.0, 1.0, 1.0, 90.0, 90.0, 90.0], [15.0] * 6)
    assert 25 < fit.rule.min_inliers <= 250
    assert fit.share_under_10 == pytest.approx(0.5)
    assert fit.median_roe_deg == pytest.approx(8.0)


def test_eval_size_parses_and_rejects() -> None:
    assert EvalSize("227x227").size == (227, 227)
    assert EvalSize("full").size is None
    for bad in ("227", "0x5", "axb"):
        with pytest.raises(ValueError):
            EvalSize(bad)


def test_metrics_come_from_the_core() -> None:
    assert metrics.rotation_error_deg([1.0, 0, 0, 0], [0.0, 1.0, 0, 0]) == pytest.approx(180.0)


def test_one_to_many_matches_are_dropped_before_solving() -> None:
    from relpose.baselines.solvers import unique_correspondences

    pa = np.array([[1.0, 2.0], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    pb = np.array([[7.0, 8.0], [9.0, 1.0], [2.0, 3.0], [2.0, 3.0]])
    ua, ub = unique_correspondences(pa, pb)
    np.testing.assert_array_equal(ua, [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(ub, [[7.0, 8.0], [2.0, 3.0]])


DTU = DATA / "dtu_scan24_384"


@pytest.fixture(scope="module")
def dtu_pairs() -> list[dict]:
    assert DTU.is_dir(), f"the test fixtures are missing: expected {DTU}"
    return datasets.load(DTU).pairs()


def test_orb_on_a_real_dtu_pair_gives_a_finite_pose_with_inliers(dtu_pairs: list[dict]) -> None:
    pair = next(p for p in dtu_pairs if (p["id_a"], p["id_b"]) == ("000000", "000001"))
    img_a, img_b = load_image(pair["image_a"]), load_image(pair["image_b"])
    k_a, k_b = np.reshape(pair["k_a"], (3, 3)), np.reshape(pair["k_b"], (3, 3))
    for name in ("orb+5pt", "orb+poselib"):
        rec = record(name, pair, estimator(name).estimate(img_a, img_b, k_a, k_b))
        assert not rec["failed"], name
        assert rec["inliers"] >= 30, rec
        assert np.all(np.isfinite(rec["q"])) and np.all(np.isfinite(rec["t"]))
        assert 0.0 <= rec["roe_deg"] <= 180.0 and 0.0 <= rec["rte_deg"] <= 180.0
    # a neighbouring pair with 78% overlap: PoseLib's pose is close to the truth
    assert rec["roe_deg"] < 10.0, rec


def test_report_writes_curves_table_and_one_row_per_method_and_pair(
    tmp_path: Path, dtu_pairs: list[dict]
) -> None:
    from relpose.report import main

    pairs_file = tmp_path / "pairs.json"
    write_pairs(pairs_file, dtu_pairs[:40])
    out = tmp_path / "report"
    assert (
        main(
            [
                "--pairs",
                str(pairs_file),
                "--size",
                "227x227",
                "--methods",
                "orb+poselib",
                "--max-pairs",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    for name in (
        "roe_curve.png",
        "roe_curve.svg",
        "rte_curve.png",
        "rte_curve.svg",
        "summary.md",
        "per_pair.csv",
        "estimates/orb+poselib.json",
        "estimates/image-blind.json",
    ):
        assert (out / name).is_file(), name
    rows = read_estimates_csv(out / "per_pair.csv")
    assert len(rows) == 8 and {r["method"] for r in rows} == {"orb+poselib", "image-blind"}
    table = (out / "summary.md").read_text()
    assert "| orb+poselib | 4 |" in table and "| image-blind | 4 |" in table


def test_report_runs_the_core_methods_beside_the_baselines(
    tmp_path: Path, dtu_pairs: list[dict]
) -> None:
    from relpose.report import main

    pairs_file = tmp_path / "pairs.json"
    write_pairs(pairs_file, dtu_pairs[:40])
    out = tmp_path / "report"
    argv = ["--pairs", str(pairs_file), "--methods", "orb+poselib", "--max-pairs", "3"]
    argv += ["--core-methods", "features,two-stage", "--size", "full", "--out", str(out)]
    assert main(argv) == 0
    table = (out / "summary.md").read_text()
    for name in ("orb+poselib", "features:xfeat", "two-stage:default", "image-blind"):
        assert f"| {name} | 3 |" in table, table
    two = json.loads((out / "estimates" / "two-stage_default.json").read_text())
    # the pair list's K for a pose from matches; the CNN's pose uses none
    sources = {(r["source"], r["intrinsics"]) for r in two}
    assert sources <= {("matches", "pair_list"), ("cnn", "none")}, two
    # the core's methods read the stored images: a squashing --size is refused
    with pytest.raises(SystemExit, match="--size full"):
        main([*argv[:-4], "--core-methods", "two-stage", "--out", str(out)])


def test_synthetic_pairs_on_disk_are_a_pair_list_with_exact_ground_truth(tmp_path: Path) -> None:
    from relpose.baselines.records import read_pairs
    from relpose.baselines.synthset import write_synthetic_pairs

    written = write_synthetic_pairs(tmp_path, seed=5, count=3, size=(96, 72), textureless_share=0.5)
    pairs = read_pairs(tmp_path / "pairs.json")
    assert pairs == written and len(pairs) == 3
    for p in pairs:
        assert p["scene"] in ("synth-textured", "synth-textureless")
        assert load_image(p["image_a"]).shape == (72, 96, 3)
        assert p["size_a"] == [96, 72]
        assert abs(np.linalg.norm(p["t"]) - 1.0) < 1e-9 and p["q"][0] >= 0.0
    # the same seed and index give the same scene, whatever the batch
    again = write_synthetic_pairs(
        tmp_path / "again", seed=5, count=1, size=(96, 72), start=2, textureless_share=0.5
    )
    assert again[0]["q"] == pairs[2]["q"]


def test_report_hybrid_takes_each_pair_from_the_part_its_fitted_rule_names(tmp_path: Path) -> None:
    """End to end with a real (untrained, tiny) CNN run by `relpose eval`."""
    import subprocess

    from relpose.baselines.records import read_pairs
    from relpose.baselines.synthset import write_synthetic_pairs
    from relpose.report import main

    repo = Path(__file__).resolve().parent.parent
    cli = Path(os.environ.get("RELPOSE_CLI") or repo / "target" / "release" / "relpose")
    assert cli.is_file(), (
        f"build the CLI first: cargo build --release ({cli} is missing, or set RELPOSE_CLI)"
    )
    model = repo / "tests" / "fixtures" / "tiny_model"
    for split, seed in (("val", 11), ("test", 12)):
        write_synthetic_pairs(
            tmp_path / split, seed=seed, count=6, size=(160, 120), textureless_share=0.5
        )
        subprocess.run(
            [
                cli,
                "eval",
                "--method",
                "cnn",
                "--pairs",
                tmp_path / split / "pairs.json",
                "--model",
                model,
                "--out-dir",
                tmp_path / f"cnn_{split}",
            ],
            check=True,
            capture_output=True,
        )
    out = tmp_path / "report"
    args = [
        "--pairs",
        str(tmp_path / "test" / "pairs.json"),
        "--size",
        "full",
        "--methods",
        "orb+poselib",
        "--hybrid",
        "orb+poselib",
    ]
    args += [
        "--cnn-estimates",
        str(tmp_path / "cnn_test" / "estimates.json"),
        "--val-pairs",
        str(tmp_path / "val" / "pairs.json"),
    ]
    args += ["--val-cnn-estimates", str(tmp_path / "cnn_val" / "estimates.json"), "--out", str(out)]
    assert main(args) == 0
    chosen = json.loads((out / "hybrid_rule.json").read_text())["chosen"]
    rule = HybridRule(chosen["min_inliers"], chosen["max_disagreement_deg"])
    classical = read_estimates(out / "estimates" / "orb+poselib.json")
    cnn = read_estimates(out / "estimates" / "cnn_tiny_model.json")
    hybrid = read_estimates(out / "estimates" / "hybrid.json")
    assert len(hybrid) == len(classical) == len(cnn) == 6
    for h, c, m in zip(hybrid, classical, cnn, strict=True):
        source = c if rule.use_classical(to_estimate(c), to_estimate(m)) else m
        assert (h["q"], h["t"], h["failed"], h["roe_deg"]) == (
            source["q"],
            source["t"],
            source["failed"],
            source["roe_deg"],
        )
        assert h["method"] == "hybrid"
    # the in-process Estimator gives the CLI's poses
    from relpose.report import run_cnn

    in_process = run_cnn(model, read_pairs(tmp_path / "test" / "pairs.json"))
    for a, b in zip(in_process, cnn, strict=True):
        assert a["method"] == b["method"] == "cnn:tiny_model"
        assert a["q"] == pytest.approx(b["q"], abs=1e-5) and a["t"] == pytest.approx(
            b["t"], abs=1e-5
        )


def test_fit_rule_uses_the_rotation_check_only_when_it_clearly_helps() -> None:
    q_near = quaternion_from_matrix(cv2.Rodrigues(np.array([0.0, 0.1, 0.0]))[0]).tolist()
    q_far = quaternion_from_matrix(cv2.Rodrigues(np.array([0.0, 1.2, 0.0]))[0]).tolist()
    cnn = _est([1.0, 0.0, 0.0, 0.0], None)
    # strong support everywhere; the far-from-CNN classical poses are the wrong ones
    classical = [_est(q_near, 400)] * 5 + [_est(q_far, 400)] * 5
    fit = fit_rule(classical, [cnn] * 10, [1.0] * 5 + [90.0] * 5, [15.0] * 5 + [8.0] * 5)
    assert fit.rule.max_disagreement_deg is not None and fit.share_under_10 == pytest.approx(1.0)
    # one wrong pose in 60: the check would gain 1/60 < 2%, so the simpler rule stays
    classical = [_est(q_near, 400)] * 59 + [_est(q_far, 400)]
    fit = fit_rule(classical, [cnn] * 60, [1.0] * 59 + [90.0], [15.0] * 59 + [8.0])
    assert fit.rule.max_disagreement_deg is None and fit.rule.min_inliers <= 400


def test_write_pairs_json_is_atomic(tmp_path: Path) -> None:
    out = tmp_path / "pairs.json"
    write_pairs(out, [{"image_a": "a.png", "image_b": "b.png"}])
    before = out.read_text()
    # a pair that cannot be written leaves the old file whole and no temporary file beside it
    with pytest.raises(TypeError):
        write_pairs(out, [{"image_a": "a.png", "image_b": object()}])
    assert out.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["pairs.json"]
