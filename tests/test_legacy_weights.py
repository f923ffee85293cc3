"""The legacy PyTorch weight reader (relpose.train.legacy_weights): it reads what torch writes in
the pre-1.6 format, tensor for tensor, and refuses anything that is not tensor data unrun."""

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from relpose import errors  # noqa: E402
from relpose.train import models  # noqa: E402
from relpose.train.legacy_weights import read_legacy_state_dict  # noqa: E402


def _save_legacy(obj: Any, path: Path) -> Path:
    torch.save(obj, path, _use_new_zipfile_serialization=False)
    return path


def test_reads_what_torch_writes_in_the_legacy_format(tmp_path: Path) -> None:
    g = torch.Generator().manual_seed(0)
    base = torch.randn(6, 5, generator=g)
    state = {
        "conv.weight": torch.randn(4, 3, 3, 3, generator=g),
        "bn.running_mean": torch.randn(7, generator=g).double(),
        "bn.num_batches_tracked": torch.tensor(12, dtype=torch.int64),
        "view.transposed": base.t(),  # strided view of a shared storage
        "view.slice": base[2:, 1:3],  # offset into the same storage
        "mask": torch.tensor([True, False, True]),
        "empty": torch.zeros(0, 3),
    }
    got = read_legacy_state_dict(_save_legacy(state, tmp_path / "w.pth"))
    assert list(got) == list(state)
    for k, v in state.items():
        assert got[k].shape == tuple(v.shape), k
        np.testing.assert_array_equal(got[k], v.numpy(), err_msg=k)


class _Payload:
    def __init__(self, command: str) -> None:
        self.command = command

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return (os.system, (self.command,))


def test_a_legacy_file_carrying_code_is_refused_unrun(tmp_path: Path) -> None:
    marker = tmp_path / "payload-ran"
    evil = _save_legacy(
        {"w": torch.ones(2), "b": _Payload(f"touch '{marker}'")}, tmp_path / "evil.pth"
    )
    with pytest.raises(errors.CheckpointError, match=r"evil\.pth: .*posix\.system|os\.system"):
        read_legacy_state_dict(evil)
    assert not marker.exists()
    with pytest.raises(errors.CheckpointError):
        models.load_effnet_weights(models.EffNetLite0Branch(32), evil)
    assert not marker.exists()


@pytest.mark.parametrize("cut", [10, 2000, -100])
def test_a_truncated_or_foreign_file_is_one_clear_error(tmp_path: Path, cut: int) -> None:
    good = _save_legacy({"w": torch.arange(500, dtype=torch.float32)}, tmp_path / "w.pth")
    bad = tmp_path / "bad.pth"
    bad.write_bytes(good.read_bytes()[:cut])
    with pytest.raises(errors.CheckpointError, match=r"bad\.pth") as e:
        read_legacy_state_dict(bad)
    assert "\n" not in str(e.value)
    zipped = tmp_path / "zip.pth"
    torch.save({"w": torch.ones(1)}, zipped)
    with pytest.raises(errors.CheckpointError, match="not"):
        read_legacy_state_dict(zipped)


def test_the_shipped_lite0_weights_read_as_data() -> None:
    state = models.read_effnet_weights()
    assert state["_conv_stem.weight"].shape == (32, 3, 3, 3)
    assert state["_fc.weight"].shape == (1000, 1280)
    assert all(v.dtype in (torch.float32, torch.int64) for v in state.values())
