"""Parquet pair lists and estimates through the Python API, and retrieval candidate pairs."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from relpose import Estimator, errors
from relpose.baselines.records import (
    read_estimates,
    read_pairs,
    write_estimates,
    write_pairs,
)
from relpose.retrieval import retrieval_pairs

REPO = Path(__file__).resolve().parent.parent
DEMO = REPO / "data" / "demo_scan" / "Rectified" / "scan1"


def _estimate(i: int, failed: bool) -> dict:
    return {
        "method": "cnn:default",
        "id_a": f"{i:03d}",
        "id_b": f"{i + 1:03d}",
        "image_a": f"/img/{i}.png",
        "image_b": None,
        "q": None if failed else [0.9, 0.1, -0.3, 0.2],
        "t": None if failed else [0.6, 0.0, 0.8],
        "q_gt": [1.0, 0.0, 0.0, 0.0],
        "t_gt": [0.0, 0.0, 1.0],
        "roe_deg": 180.0 if failed else 12.5 + i,
        "rte_deg": 180.0 if failed else 36.5,
        "failed": failed,
        "inliers": 3 if failed else None,
        "time_ms": 0.25 * i,
    }


def test_estimates_and_pairs_round_trip_through_parquet(tmp_path: Path) -> None:
    recs = [_estimate(i, i == 1) for i in range(4)]
    write_estimates(tmp_path / "e.parquet", recs)
    assert (tmp_path / "e.parquet").read_bytes()[:4] == b"PAR1"
    assert read_estimates(tmp_path / "e.parquet") == read_estimates_json(tmp_path, recs)
    pair = {
        "scene": "s",
        "index_a": 0,
        "index_b": 1,
        "id_a": "000",
        "id_b": "001",
        "image_a": "a.png",
        "image_b": "b.png",
        "size_a": [640, 480],
        "size_b": [640, 480],
        "k_a": [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0],
        "k_b": [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0],
        "q": [1.0, 0.0, 0.0, 0.0],
        "t": [1.0, 0.0, 0.0],
        "overlap": 0.5,
        "baseline": 2.0,
        "axis_angle_deg": 3.0,
    }
    write_pairs(tmp_path / "p.parquet", [pair])
    back = read_pairs(tmp_path / "p.parquet")
    assert back[0]["k_a"] == pair["k_a"] and back[0]["q"] == pair["q"]
    assert back[0]["image_a"] == str(tmp_path / "a.png")
    try:
        import pyarrow.parquet as pq
    except ImportError:
        return
    table = pq.read_table(tmp_path / "e.parquet")
    assert table.num_rows == 4 and table.column("q_w").to_pylist()[1] is None


def read_estimates_json(tmp_path: Path, recs: list[dict]) -> list[dict]:
    write_estimates(tmp_path / "e.json", recs)
    return read_estimates(tmp_path / "e.json")


def test_a_bad_parquet_file_is_a_records_error(tmp_path: Path) -> None:
    (tmp_path / "bad.parquet").write_bytes(b"PAR1 not really PAR1")
    with pytest.raises(errors.RecordsError):
        read_estimates(tmp_path / "bad.parquet")


def test_retrieval_pairs_of_a_folder(tmp_path: Path) -> None:
    for pos in ("001", "002", "003"):
        shutil.copy(DEMO / f"rect_{pos}_3_r5000.png", tmp_path)
    est = Estimator()
    pairs = retrieval_pairs(tmp_path, 1, est)
    assert 2 <= len(pairs) <= 3
    for p in pairs:
        assert p["q"] is None and p["k_a"] is None and p["size_a"] == [400, 300]
        assert p["index_a"] < p["index_b"] and p["scene"] == tmp_path.name
    listed = retrieval_pairs(sorted(tmp_path.iterdir()), 2, est, exact_max=0, scene="x")
    assert len(listed) == 3 and {p["scene"] for p in listed} == {"x"}
    with pytest.raises(errors.PairsError):
        retrieval_pairs(tmp_path, 0, est)


def test_retrieval_ids_stay_unique_and_unreadable_images_need_keep_going(tmp_path: Path) -> None:
    # a.png and a.jpg share a stem: their ids are the file names; an unreadable image ends the
    # search unless keep_going leaves it out with a warning.
    shutil.copy(DEMO / "rect_001_3_r5000.png", tmp_path / "a.png")
    shutil.copy(DEMO / "rect_002_3_r5000.png", tmp_path / "b.png")
    from PIL import Image

    Image.open(DEMO / "rect_003_3_r5000.png").save(tmp_path / "a.jpg")
    (tmp_path / "notes.ppm").write_bytes(b"P6 not listed")
    est = Estimator(method="cnn")
    ids = {p["id_a"] for p in retrieval_pairs(tmp_path, 2, est)} | {
        p["id_b"] for p in retrieval_pairs(tmp_path, 2, est)
    }
    assert ids == {"a.png", "a.jpg", "b"}
    (tmp_path / "c.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=r"c\.png"):
        retrieval_pairs(tmp_path, 2, est)
    with pytest.warns(UserWarning, match="1 of 4 images could not be read"):
        pairs = retrieval_pairs(tmp_path, 2, est, keep_going=True)
    assert len(pairs) == 3 and all("c.png" not in p["image_a"] + p["image_b"] for p in pairs)
