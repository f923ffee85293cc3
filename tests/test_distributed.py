"""The Ray Data pipeline (relpose.distributed) on a local Ray cluster: the same records as
``relpose infer --pairs`` on the demo scan, written as Parquet. Skipped without Ray
(``pip install relpose[distributed]``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip(
    "ray", reason="Ray is an optional extra: pip install 'relpose[distributed]'"
)
pq = pytest.importorskip("pyarrow.parquet")

import relpose  # noqa: E402
from relpose import distributed  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SCAN = REPO / "data" / "demo_scan" / "Rectified" / "scan1"

# Ray Data opens a log file per dataset and leaves it to the garbage collector, which then
# warns (ResourceWarning) inside whatever test runs: Ray's file, not ours.
pytestmark = pytest.mark.filterwarnings("ignore:unclosed file .*ray-data:ResourceWarning")


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A local Ray cluster of 2 CPUs for the module; its address."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def pair_list(tmp_path_factory: pytest.TempPathFactory, cli: Path) -> Path:
    """The demo scan's pairs at overlap 0.7 (a few hundred, over its 49 images)."""
    out = tmp_path_factory.mktemp("ray") / "pairs.json"
    subprocess.run(
        [str(cli), "pairs", "--dtu", str(SCAN), "--min-overlap", "0.7", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return out


@pytest.fixture(scope="module")
def reference(pair_list: Path, cli: Path) -> list[dict]:
    """``relpose infer --pairs`` on the same list."""
    out = pair_list.with_name("cli.json")
    subprocess.run(
        [str(cli), "infer", "--method", "cnn", "--pairs", str(pair_list), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return json.loads(out.read_text())


def _vector(row: dict, name: str) -> list[float] | None:
    values = row.get(name)
    return None if values is None else [float(v) for v in values]


def _rows(out: Path) -> list[dict]:
    """The records of a Parquet file, read by the core; pyarrow reads the same file (the
    flat columns of docs/FORMATS.md) and agrees."""
    rows = relpose._relpose.read_estimates(out)
    table = pq.read_table(out)
    # The columns, in order, are the core's estimates CSV header (docs/FORMATS.md).
    csv = out.with_suffix(".columns.csv")
    relpose._relpose.write_estimates(csv, rows[:1])
    assert table.column_names == csv.read_text().splitlines()[0].split(",")
    csv.unlink()
    flat = table.to_pylist()
    assert len(flat) == len(rows)
    for f, r in zip(flat, rows):
        assert f["image_a"] == r["image_a"]
        assert (f["q_w"] is None) == (r.get("q") is None)
        if f["q_w"] is not None:
            assert f["q_w"] == r["q"][0] and f["t_z"] == r["t"][2]
    return rows


def test_ray_pipeline_matches_relpose_infer(
    cluster: str, pair_list: Path, reference: list[dict]
) -> None:
    out = pair_list.with_name("ray.parquet")
    stats = distributed.estimate_pairs(pair_list, out, actors=1, batch_size=8, method="cnn")
    rows = _rows(out)
    assert stats.pairs == len(reference) == len(rows) > 100
    assert stats.images == 49
    worst = 0.0
    for row, ref in zip(rows, reference):
        for key in ("method", "id_a", "id_b", "image_a", "image_b", "failed", "inliers"):
            assert row.get(key) == ref.get(key), key
        for name in ("q", "t", "q_gt", "t_gt"):
            got, want = _vector(row, name), ref[name]
            assert (got is None) == (want is None), name
            if got is not None:
                worst = max(worst, float(np.max(np.abs(np.subtract(got, want)))))
        for key in ("roe_deg", "rte_deg"):
            assert math.isclose(row[key], ref[key], abs_tol=1e-3), key
        assert row["time_ms"] > 0
    assert worst < 1e-5
    # No temporary file is left beside the output.
    assert sorted(p.name for p in out.parent.iterdir() if p.name.startswith(".")) == []


def test_command_line_on_a_running_cluster(
    cluster: str, pair_list: Path, reference: list[dict], tmp_path: Path
) -> None:
    # The first 12 pairs (over 10 images), with images relative to --images.
    few = [
        dict(p, image_a=Path(p["image_a"]).name, image_b=Path(p["image_b"]).name)
        for p in json.loads(pair_list.read_text())[:12]
    ]
    lst = tmp_path / "few.json"
    lst.write_text(json.dumps(few))
    out = tmp_path / "sub" / "est.parquet"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "relpose.distributed",
            "--pairs",
            str(lst),
            "--images",
            str(SCAN),
            "--out",
            str(out),
            "--address",
            cluster,
            "--actors",
            "1",
            "--method",
            "cnn",
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "12 pairs over 10 images" in run.stderr
    rows = _rows(out)
    assert [r["image_a"] for r in rows] == [p["image_a"] for p in few]
    for row, ref in zip(rows, reference[:12]):
        assert np.allclose(_vector(row, "q"), ref["q"], atol=1e-5)

    bad = subprocess.run(
        [sys.executable, "-m", "relpose.distributed", "--pairs", str(pair_list), "--out", "x.json"],
        check=False,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "must end in .parquet" in bad.stderr


def test_errors_name_the_input_before_starting_ray(tmp_path: Path) -> None:
    empty = tmp_path / "empty.json"
    empty.write_text("[]")
    with pytest.raises(ValueError, match="empty"):
        distributed.estimate_pairs(empty, tmp_path / "o.parquet")
    lst = tmp_path / "l.json"
    lst.write_text(json.dumps([{"id_a": "1", "id_b": "2", "image_a": "a.png", "image_b": None}]))
    with pytest.raises(ValueError, match="pair 0 has no image_b"):
        distributed.estimate_pairs(lst, tmp_path / "o.parquet")
    with pytest.raises(ValueError, match="is the pair list"):
        distributed.estimate_pairs(lst, lst)
    assert not (tmp_path / "o.parquet").exists()


def test_two_stage_and_features_give_the_records_of_relpose_infer(
    cluster: str, pair_list: Path, cli: Path, tmp_path: Path
) -> None:
    # the default method is the CLI's; each stretch of the list runs through the core's
    # estimator: the records of `relpose infer --pairs` on the same list (time aside)
    lst = tmp_path / "few.json"
    lst.write_text(json.dumps(json.loads(pair_list.read_text())[:10]))
    for method in ("two-stage", "features"):
        ref = tmp_path / f"{method}.json"
        subprocess.run(
            [str(cli), "infer", "--method", method, "--pairs", str(lst), "--out", str(ref)],
            check=True,
            capture_output=True,
        )
        want = json.loads(ref.read_text())
        out = tmp_path / f"{method}.parquet"
        kwargs = {} if method == "two-stage" else {"method": method}
        stats = distributed.estimate_pairs(lst, out, actors=1, **kwargs)
        rows = _rows(out)
        assert stats.pairs == len(rows) == len(want) == 10 and stats.encode_s == 0.0
        for row, ref_row in zip(rows, want, strict=True):
            assert (
                row["method"]
                == ref_row["method"]
                == f"{method}:" + ("default" if method == "two-stage" else "xfeat")
            )
            for key in ("image_a", "failed", "inliers", "source", "intrinsics"):
                assert row.get(key) == ref_row.get(key), key
            assert math.isclose(row["confidence"], ref_row["confidence"], abs_tol=1e-9)
            np.testing.assert_allclose(_vector(row, "q"), ref_row["q"], atol=1e-9)
            np.testing.assert_allclose(_vector(row, "t"), ref_row["t"], atol=1e-9)
    with pytest.raises(ValueError, match="unknown method 'sift'"):
        distributed.estimate_pairs(lst, tmp_path / "o.parquet", method="sift")


@pytest.mark.parametrize("method", ["cnn", "two-stage"])
def test_an_unreadable_image_is_the_cores_error_and_leaves_no_output(
    cluster: str, pair_list: Path, tmp_path: Path, method: str
) -> None:
    pairs = json.loads(pair_list.read_text())[:2]
    pairs[1]["image_b"] = str(tmp_path / "missing.png")
    lst = tmp_path / "bad.json"
    lst.write_text(json.dumps(pairs))
    with pytest.raises(FileNotFoundError, match=r"missing\.png") as info:
        distributed.estimate_pairs(lst, tmp_path / "o.parquet", actors=1, method=method)
    assert isinstance(info.value, relpose.RelposeError)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]
