"""Records across the binding: the core's serde types as plain Python values (dicts, lists,
numbers, str, None) both ways, and a Python value that does not fit is a ``RecordsError``
naming the field (no JSON text in between)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from relpose import _relpose, datasets, errors

FIXTURES = Path(__file__).parent / "fixtures"
DTU_CAL = FIXTURES / "data" / "dtu_calibration" / "cal18"


@pytest.fixture(scope="module")
def pair() -> dict:
    """A generated pair with every field (ground truth, K, sizes, overlap)."""
    return datasets.load_dtu_rig(DTU_CAL).pairs(min_overlap=0.7)[0]


def test_a_record_round_trips_dict_core_dict_unchanged(pair: dict, tmp_path: Path) -> None:
    q, t = [0.99, 0.0, 0.1, 0.0], [0.0, 0.6, 0.8]
    rec = _relpose.estimate_record("m", pair, q, t, 2.5, 7)
    # Vectors are lists (not the tuples serde makes of arrays), integers stay ints.
    for name in ("q", "t", "q_gt", "t_gt"):
        assert type(rec[name]) is list and all(type(x) is float for x in rec[name]), name
    for name in ("size_a", "size_b"):
        assert type(pair[name]) is list and all(type(x) is int for x in pair[name]), name
    assert type(pair["k_a"]) is list and len(pair["k_a"]) == 9
    assert rec["inliers"] == 7 and type(rec["inliers"]) is int
    assert rec["q_gt"] == pair["q"] and rec["t_gt"] == pair["t"] and rec["id_a"] == pair["id_a"]
    assert rec["q"] == q and rec["t"] == t  # kept as given, bit for bit
    # dict -> core -> file -> core -> dict: the same values, and the dict's keys in the order
    # of the file the core writes (docs/FORMATS.md).
    path = tmp_path / "e.json"
    _relpose.write_estimates(path, [rec])
    assert _relpose.read_estimates(path) == [rec]
    (written,) = json.loads(path.read_text())
    assert written == rec and list(written) == list(rec)
    pairs_path = tmp_path / "p.json"
    _relpose.write_pairs(pairs_path, [pair])
    assert _relpose.read_pairs(pairs_path) == [pair]
    assert list(json.loads(pairs_path.read_text())[0]) == list(pair)
    # A failure and a summary come back as plain values too.
    failed = _relpose.estimate_record("m", pair)
    assert failed["q"] is None and failed["failed"] is True and failed["roe_deg"] == 180.0
    s = _relpose.summarise([rec, failed])
    assert s["pairs"] == 2 and s["failures"] == 1 and s["roe"]["count"] == 2
    summary = tmp_path / "summary.json"
    _relpose.write_summaries(summary, [s])
    assert json.loads(summary.read_text()) == [s]
    # Tuples are taken where lists are (as JSON had them).
    assert _relpose.estimate_record("m", pair, tuple(q), tuple(t), 2.5, 7) == rec


@pytest.mark.parametrize(
    ("call", "where"),
    [
        (lambda p, r: _relpose.estimate_record("m", dict(p, q="abcd")), r"^pair\.q\[0\]: "),
        (lambda p, r: _relpose.estimate_record("m", dict(p, k_a=[1.0, 2.0])), r"^pair\.k_a: "),
        (
            lambda p, r: _relpose.estimate_record("m", dict(p, size_a=[1.5, 2])),
            r"^pair\.size_a\[0\]",
        ),
        (lambda p, r: _relpose.summarise([r, dict(r, roe_deg="x")]), r"^records\[1\]\.roe_deg: "),
        # `failed` only from a boolean: "false" is not taken as true.
        (lambda p, r: _relpose.summarise([dict(r, failed="false")]), r"^records\[0\]\.failed: "),
        (lambda p, r: _relpose.summarise([{"failed": False}]), r"^records\[0\]: missing .*method"),
        (
            lambda p, r: _relpose.write_summaries("s.json", [{"method": 1}]),
            r"^summaries\[0\]\.method",
        ),
        # Values the JSON text could not hold (NaN) are refused by the core's checks.
        (
            lambda p, r: _relpose.summarise([dict(r, time_ms=float("nan"))]),
            r"^records\[0\]: time_ms NaN",
        ),
        (lambda p, r: _relpose.estimate_record("m", dict(p, q=[0, 0, 0, 0])), r"^pair: q is not"),
    ],
    ids=[
        "str-vector",
        "short-k",
        "float-size",
        "str-angle",
        "str-bool",
        "missing",
        "summary",
        "nan",
        "zero-q",
    ],
)
def test_a_bad_field_raises_records_error_naming_it(pair: dict, call, where: str) -> None:
    rec = _relpose.estimate_record("m", pair, pair["q"], pair["t"])
    with pytest.raises(errors.RecordsError, match=where) as e:
        call(pair, rec)
    assert isinstance(e.value, ValueError)


def test_bad_pairs_are_refused_before_anything_is_written(pair: dict, tmp_path: Path) -> None:
    out = tmp_path / "p.csv"
    with pytest.raises(errors.RecordsError, match=r"^pairs\[1\]: overlap 2"):
        _relpose.write_pairs(out, [pair, dict(pair, overlap=2.0)])
    with pytest.raises(errors.RecordsError, match=r"^pairs: "):
        _relpose.write_pairs(out, 5)
    assert not out.exists()


def test_an_hloc_pairs_txt_round_trips_and_resolves_against_images_dir(tmp_path: Path) -> None:
    path = tmp_path / "pairs.txt"
    _relpose.write_pairs(path, [{"image_a": "a.png", "image_b": "sub/b.png"}])
    assert path.read_text() == "a.png sub/b.png\n"
    (back,) = _relpose.read_pairs(path, images_dir=tmp_path / "images")
    assert back["image_a"] == str(tmp_path / "images" / "a.png")
    assert back["image_b"] == str(tmp_path / "images" / "sub" / "b.png")
    assert back["q"] is None and back["k_a"] is None
    bad = tmp_path / "bad.txt"
    with pytest.raises(errors.RecordsError, match=r"'a b.png'|\"a b.png\" holds whitespace"):
        _relpose.write_pairs(bad, [{"image_a": "a b.png", "image_b": "c.png"}])
    assert not bad.exists()
    path.write_text("# hloc\na.png b.png c.png\n")
    with pytest.raises(errors.RecordsError, match=r"pairs.txt:2: 3 field"):
        _relpose.read_pairs(path)
