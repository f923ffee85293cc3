"""``confidence``: the core's model is the one benches/confidence_calibration.py fits (the same
features, the same weights), on real records of every kind (matches with and without K, the
CNN's pose, features without a CNN)."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
FIT = REPO / "crates" / "relpose-core" / "src" / "pipeline" / "confidence_fit.rs"


def _bench():
    spec = importlib.util.spec_from_file_location(
        "confidence_calibration", REPO / "benches" / "confidence_calibration.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # (its dataclasses look themselves up there)
    spec.loader.exec_module(module)
    return module


def _weights() -> dict[str, np.ndarray]:
    text = FIT.read_text()
    found = re.findall(r"pub const (\w+): \[f64; \d+\] = \[([^\]]*)\];", text)
    return {
        name: np.array([float(v) for v in values.split(",") if v.strip()]) for name, values in found
    }


def test_the_cores_confidence_is_the_fitted_model(cli: Path, data: Path, tmp_path: Path) -> None:
    bench = _bench()
    w = _weights()
    assert set(w) == {"WITH_CNN", "WITHOUT_CNN", "CNN", "CNN_METHOD"}
    assert len(w["WITH_CNN"]) == len(bench.MATCH_FEATURES) + 1
    # the script's features are the core's, by name and order
    core = (FIT.parent / "confidence.rs").read_text()
    names = re.search(r"MATCH_FEATURES: \[&str; \d+\] = \[([^\]]*)\]", core)
    assert names is not None
    assert re.findall(r'"(\w+)"', names.group(1)) == bench.MATCH_FEATURES
    model = bench.Model(w["WITH_CNN"], w["WITHOUT_CNN"], w["CNN"], w["CNN_METHOD"])
    every = tmp_path / "all.json"
    scan = data / "dtu_scan24_384" / "scan24_par.txt"
    subprocess.run(
        [cli, "pairs", scan, "--min-overlap", "0.3", "--out", every],
        check=True,
        capture_output=True,
    )
    pairs = json.loads(every.read_text())
    # neighbours and wide baselines: poses from matches, and the CNN's where matching is weak
    chosen = pairs[:4] + pairs[-4:]
    with_k = tmp_path / "k.json"
    with_k.write_text(json.dumps(chosen))
    no_k = tmp_path / "no_k.json"
    no_k.write_text(
        json.dumps([{k: v for k, v in p.items() if k not in ("k_a", "k_b")} for p in chosen])
    )
    seen = set()
    for variant, lst in (("k", with_k), ("no_k", no_k)):
        for method in ("two-stage", "features", "cnn"):
            out = tmp_path / f"{variant}-{method}.json"
            subprocess.run(
                [cli, "infer", "--pairs", lst, "--method", method, "--no-exif", "--out", out],
                check=True,
                capture_output=True,
            )
            for r in json.loads(out.read_text()):
                if r["failed"]:
                    continue
                r["_variant"], r["_scene"] = variant, "test"
                seen.add((method, r.get("source"), r.get("cnn_deg") is not None))
                assert 0.0 <= r["confidence"] <= 1.0, r
                assert r["confidence"] == pytest.approx(model.predict(r), abs=1e-6), r
    # matches with the CNN at hand (two-stage) and without (features), the CNN alone
    want = {("two-stage", "matches", True), ("features", "matches", False), ("cnn", None, False)}
    assert want <= seen, seen
