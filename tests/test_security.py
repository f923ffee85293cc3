"""Trust boundaries (docs/SECURITY.md): files relpose is handed cannot make it run their code or
read files outside themselves."""

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from relpose import _relpose, errors

FIXTURES = Path(__file__).parent / "fixtures"
TINY = FIXTURES / "tiny_model"


class _Payload:
    """Pickles as "call os.system(command)": what a malicious checkpoint carries."""

    def __init__(self, command: str) -> None:
        self.command = command

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (os.system, (self.command,))


def _malicious_checkpoint(path: Path, marker: Path) -> Path:
    torch.save({"config": {}, "model": {}, "step": _Payload(f"touch '{marker}'")}, path)
    return path


def test_a_checkpoint_carrying_code_is_refused_unrun(tmp_path: Path) -> None:
    from relpose.train.train import load_checkpoint

    marker = tmp_path / "payload-ran"
    evil = _malicious_checkpoint(tmp_path / "evil.pt", marker)
    with pytest.raises(errors.CheckpointError, match=r"evil\.pt was not loaded") as e:
        load_checkpoint(evil)
    assert "\n" not in str(e.value)
    assert not marker.exists()


def test_export_refuses_a_checkpoint_carrying_code(tmp_path: Path) -> None:
    marker = tmp_path / "payload-ran"
    evil = _malicious_checkpoint(tmp_path / "evil.pt", marker)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "relpose.train.export",
            "--checkpoint",
            str(evil),
            "--out",
            str(tmp_path / "m"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 1, out.stderr
    assert out.stderr.startswith("error: ") and out.stderr.count("\n") == 1, out.stderr
    assert "was not loaded" in out.stderr
    assert not marker.exists()
    assert not (tmp_path / "m").exists()


def test_resuming_refuses_a_last_checkpoint_carrying_code(tmp_path: Path) -> None:
    from relpose.train.models import ModelConfig
    from relpose.train.train import TrainOptions, train

    marker = tmp_path / "payload-ran"
    run = tmp_path / "run"
    run.mkdir()
    _malicious_checkpoint(run / "last.pt", marker)
    config = ModelConfig(
        branch="cnnB",
        head="mlp",
        input_width=67,
        input_height=67,
        reduce=8,
        hidden=32,
        pretrained=False,
    )
    with pytest.raises(errors.CheckpointError):
        train(run, config, TrainOptions(batch_size=2), max_steps=1, progress=False)
    assert not marker.exists()


def test_checkpoints_hold_plain_data_only(tmp_path: Path) -> None:
    from relpose.train.train import _atomic_save, load_checkpoint

    plain = {
        "config": {"arch": "x", "mean": (0.1, 0.2)},
        "model": {"w": torch.ones(2)},
        "step": 3,
        "best_score": float("inf"),
        "stream": {"next_index": {"a": 1}, "draws": 2},
    }
    _atomic_save(plain, tmp_path / "ok.pt")
    back = load_checkpoint(tmp_path / "ok.pt")
    assert back["step"] == 3 and torch.equal(back["model"]["w"], torch.ones(2))
    # A value torch.load(weights_only=True) would refuse is caught when saving, not later.
    with pytest.raises(TypeError, match=r"checkpoint\['stream'\]\['draws'\] is a numpy"):
        _atomic_save({**plain, "stream": {"draws": np.int64(2)}}, tmp_path / "bad.pt")
    assert not (tmp_path / "bad.pt").exists()


def _external_data_model(folder: Path, location: str | None = None) -> Path:
    """The tiny fixture model with the encoder's weights stored outside encoder.onnx, in
    ``<folder name>.bin`` beside it; the model then names ``location`` instead, if given.
    Returns the data file."""
    import onnx
    from onnx.external_data_helper import convert_model_to_external_data

    shutil.copytree(TINY, folder)
    name = f"{folder.name}.bin"
    encoder = onnx.load(folder / "encoder.onnx")
    convert_model_to_external_data(
        encoder, all_tensors_to_one_file=True, location=name, size_threshold=0
    )
    onnx.save_model(encoder, folder / "encoder.onnx")
    if location is not None:
        for tensor in encoder.graph.initializer:
            for entry in tensor.external_data:
                if entry.key == "location":
                    entry.value = location
        onnx.save_model(encoder, folder / "encoder.onnx")
    return folder / name


def test_external_data_is_read_from_the_model_folder_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("onnx")
    image = np.random.default_rng(0).integers(0, 255, size=(48, 64, 3), dtype=np.uint8)
    reference = _relpose.Estimator(TINY, threads=1).embed(image)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    # Inside the folder: read from the folder (not from the working directory).
    inside = tmp_path / "inside"
    _external_data_model(inside)
    np.testing.assert_allclose(
        _relpose.Estimator(inside, threads=1).embed(image), reference, atol=1e-6
    )
    # A model naming data that is not in its folder is refused, even when the working
    # directory has a file of that name.
    missing = tmp_path / "missing"
    shutil.move(_external_data_model(missing), work / "missing.bin")
    with pytest.raises(errors.ModelError, match=r"encoder\.onnx"):
        _relpose.Estimator(missing, threads=1)
    # Locations that leave the folder are refused.
    for k, location in enumerate(("../outside.bin", str(work / "outside.bin"))):
        folder = tmp_path / f"escape{k}"
        data = _external_data_model(folder, location)
        shutil.copy(data, tmp_path / "outside.bin")
        shutil.copy(data, work / "outside.bin")
        with pytest.raises(errors.ModelError, match=r"encoder\.onnx"):
            _relpose.Estimator(folder, threads=1)


def test_saving_a_checkpoint_follows_no_planted_link(tmp_path: Path) -> None:
    from relpose.train.train import _atomic_save, load_checkpoint

    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    run = tmp_path / "run"
    run.mkdir()
    # Someone who may write into the run folder links the names a save might use.
    for name in ("last.tmp", "last.pt.tmp", ".last.pt.tmp"):
        (run / name).symlink_to(victim)
    _atomic_save({"config": {}, "model": {}, "step": 1}, run / "last.pt")
    assert victim.read_text() == "precious"
    assert load_checkpoint(run / "last.pt")["step"] == 1
    assert not (run / "last.pt").is_symlink()
    assert sorted(p.name for p in run.iterdir() if not p.is_symlink()) == ["last.pt"]
