"""Checkpoints of a training run, written and read as plain data only (no code to unpickle),
and a model's start from an exported model folder's weights."""

from __future__ import annotations

import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from relpose.errors import CheckpointError
from relpose.train.models import ModelConfig, SiamesePoseNet, build_model

_PLAIN = (bool, int, float, str, type(None), torch.Tensor)


def _check_plain(obj: Any, where: str = "checkpoint") -> None:
    """Raise TypeError unless ``obj`` is made of dicts, lists, tuples, numbers, strings, None and
    tensors only: what :func:`load_checkpoint` reads back (``torch.load(weights_only=True)``)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, (str, int)):
                raise TypeError(f"{where} has a key of type {type(k).__name__}: {k!r}")
            _check_plain(v, f"{where}[{k!r}]")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _check_plain(v, f"{where}[{i}]")
    elif not isinstance(obj, _PLAIN):
        raise TypeError(
            f"{where} is a {type(obj).__module__}.{type(obj).__name__}; checkpoints hold only "
            "dicts, lists, numbers, strings and tensors"
        )


def _atomic_save(obj: Any, path: Path) -> None:
    """Write ``obj`` to ``path`` through a new, unpredictably named file beside it (created with
    O_EXCL, so a link planted in a shared folder is never followed), renamed over ``path``."""
    _check_plain(obj)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint written by :func:`train` (model config, weights, optimiser, progress).

    It is read with ``torch.load(weights_only=True)``: dicts, lists, numbers, strings and tensors
    only. A pickle that names anything else (a class to build, a function to call: code that
    would run on loading) is refused with :class:`relpose.errors.CheckpointError`, unrun."""
    path = Path(path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise CheckpointError(
            f"{path} was not loaded: a relpose checkpoint holds only plain data and tensors, and "
            "this file holds something else (code that would run on loading) or is damaged"
        ) from None
    if not isinstance(ck, dict) or not {"config", "model"} <= ck.keys():
        raise CheckpointError(f"{path} is not a relpose checkpoint (no config and model entries)")
    return ck


def model_from_checkpoint(checkpoint: str | Path | dict[str, Any]) -> SiamesePoseNet:
    """The model of a checkpoint (a path, or what :func:`load_checkpoint` returned), in eval
    mode."""
    ck = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint)
    config = ModelConfig.from_dict({**ck["config"], "pretrained": False})
    model = build_model(config)
    model.load_state_dict(ck["model"])
    model.config = ModelConfig.from_dict(ck["config"])
    return model.eval()


def load_exported_weights(model: torch.nn.Module, folder: str | Path) -> list[str]:
    """Copies the trained tensors of an exported model folder (``encoder.onnx`` and
    ``head.onnx``, whose initializers keep the PyTorch parameter names) into ``model``;
    returns the state-dict keys set. Every trainable tensor outside the pretrained branch must
    be found with the same shape (else ValueError): a different architecture is an error,
    not a partial start. Only ONNX protobufs are read (no pickle)."""
    import onnx
    from onnx import numpy_helper

    folder = Path(folder)
    tensors: dict[str, np.ndarray] = {}
    for name in ("encoder.onnx", "head.onnx"):
        path = folder / name
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: no such model file (expected an exported model folder)"
            )
        for init in onnx.load(str(path)).graph.initializer:
            if not init.name.startswith("onnx::"):
                tensors[init.name] = numpy_helper.to_array(init)
    state = model.state_dict()
    wanted = [
        k for k in state if not k.startswith("encoder.branch.") and state[k].is_floating_point()
    ]
    copied = []
    for key in wanted:
        hits = [n for n in tensors if key == n or key.endswith("." + n)]
        if len(hits) != 1:
            raise ValueError(
                f"{folder}: {key} of the model is {'missing' if not hits else 'ambiguous'} "
                f"in the exported tensors ({len(tensors)} named); was it exported from this architecture?"
            )
        value = torch.from_numpy(np.array(tensors[hits[0]], copy=True))
        if tuple(value.shape) != tuple(state[key].shape):
            raise ValueError(
                f"{folder}: {hits[0]} has shape {tuple(value.shape)}, the model's {key} {tuple(state[key].shape)}"
            )
        state[key] = value.to(state[key].dtype)
        copied.append(key)
    model.load_state_dict(state)
    return copied
