"""Export a trained model to the model folder of docs/FORMATS.md and check it against PyTorch.

``python -m relpose.train.export --checkpoint runs/NAME/best.pt --out models/default``

writes ``encoder.onnx`` (``image`` [N, 3, H, W] -> ``embedding``) and ``head.onnx``
(``embedding_a``, ``embedding_b`` -> raw ``q`` [N, 4], ``t`` [N, 3]), with the model's metadata
in the encoder's ``metadata_props``, then runs both graphs in onnxruntime and compares them with
PyTorch (the SPP models at several input sizes, non-square and 1600x1200 included).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch import nn

from relpose import _relpose
from relpose.train.models import ModelConfig, SiamesePoseNet

FORMAT_VERSION = "1"
CONVENTION = "x2 = R x1 + t (world->camera, OpenCV axes); q = (w,x,y,z) Hamilton, w >= 0; |t| = 1"
OPSET = 17
#: Input sizes (W, H) the export-parity check uses for models that take any size.
DYNAMIC_CHECK_SIZES = ((227, 227), (320, 240), (227, 300), (323, 323), (1600, 1200))


class _Head(nn.Module):
    def __init__(self, model: SiamesePoseNet) -> None:
        super().__init__()
        self.head = model.head

    def forward(
        self, embedding_a: torch.Tensor, embedding_b: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        q, t = self.head(embedding_a, embedding_b)
        return q, t


def model_metadata(config: ModelConfig, description: str, training_data: str) -> dict[str, str]:
    """The ``relpose.*`` metadata of docs/FORMATS.md for a model."""
    meta = {
        str(k): str(v)
        for k, v in _relpose.input_policy_metadata(
            config.input_width,
            config.input_height,
            "squash",
            None,
            list(config.mean),
            list(config.std),
        ).items()
    }
    if config.dynamic_input:
        meta["relpose.input_size"] = "dynamic"
    meta.update(
        {
            "relpose.format": FORMAT_VERSION,
            "relpose.arch": config.arch,
            "relpose.channels": config.channels,
            "relpose.convention": CONVENTION,
            "relpose.training_data": training_data,
            "relpose.description": description,
            "relpose.version": _relpose.__version__,
            "relpose.train_config": json.dumps(config.to_dict(), sort_keys=True),
        }
    )
    return meta


def read_metadata(model_dir: str | Path) -> dict[str, str]:
    """The ``metadata_props`` of a model folder's ``encoder.onnx``."""
    m = onnx.load(str(Path(model_dir) / "encoder.onnx"), load_external_data=False)
    return {p.key: p.value for p in m.metadata_props}


def config_from_metadata(meta: dict[str, str]) -> ModelConfig:
    """The :class:`ModelConfig` an exported model was built from."""
    return ModelConfig.from_dict(json.loads(meta["relpose.train_config"]))


def _export(
    module: nn.Module,
    args: tuple[torch.Tensor, ...],
    path: Path,
    inputs: list[str],
    outputs: list[str],
    axes: dict[str, dict[int, str]],
) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            args,
            str(path),
            input_names=inputs,
            output_names=outputs,
            dynamic_axes=axes,
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )


def _to_fp16_weights(path: Path) -> None:
    """Store the large float32 initialisers as float16 (Cast back to float32 in the graph)."""
    from onnx import helper, numpy_helper

    m = onnx.load(str(path))
    g = m.graph
    new_nodes = []
    for init in list(g.initializer):
        if init.data_type != onnx.TensorProto.FLOAT or int(np.prod(init.dims)) < 1024:
            continue
        arr = numpy_helper.to_array(init).astype(np.float16)
        name16 = init.name + "_fp16"
        g.initializer.append(numpy_helper.from_array(arr, name16))
        new_nodes.append(helper.make_node("Cast", [name16], [init.name], to=onnx.TensorProto.FLOAT))
        g.initializer.remove(init)
    for n in reversed(new_nodes):
        g.node.insert(0, n)
    onnx.save(m, str(path))


def export_model(
    model: SiamesePoseNet,
    out_dir: str | Path,
    description: str = "",
    training_data: str = "",
    fp16: bool = False,
    extra_metadata: dict[str, str] | None = None,
) -> Path:
    """Write ``encoder.onnx`` and ``head.onnx`` for ``model`` into ``out_dir``; returns it."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    cfg = model.config
    image = torch.zeros(2, 3, cfg.input_height, cfg.input_width)
    img_axes = {0: "batch", 2: "height", 3: "width"} if cfg.dynamic_input else {0: "batch"}
    enc_path, head_path = out / "encoder.onnx", out / "head.onnx"
    with torch.no_grad():
        emb = model.encoder(image)

    def emb_axes(side: str) -> dict[int, str]:
        # a map embedding of a model that takes any size has any map size
        if cfg.dynamic_input and emb.dim() == 4:
            return {0: "batch", 2: f"map_height{side}", 3: f"map_width{side}"}
        return {0: "batch"}

    _export(
        model.encoder,
        (image,),
        enc_path,
        ["image"],
        ["embedding"],
        {"image": img_axes, "embedding": emb_axes("")},
    )
    _export(
        _Head(model).eval(),
        (emb, emb),
        head_path,
        ["embedding_a", "embedding_b"],
        ["q", "t"],
        {
            "embedding_a": emb_axes("_a"),
            "embedding_b": emb_axes("_b"),
            "q": {0: "batch"},
            "t": {0: "batch"},
        },
    )
    if fp16:
        _to_fp16_weights(enc_path)
        _to_fp16_weights(head_path)
    meta = model_metadata(cfg, description, training_data)
    meta.update(extra_metadata or {})
    m = onnx.load(str(enc_path))
    del m.metadata_props[:]
    for k, v in sorted(meta.items()):
        m.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(m)
    onnx.save(m, str(enc_path))
    onnx.checker.check_model(onnx.load(str(head_path)))
    return out


def check_parity(
    model: SiamesePoseNet,
    model_dir: str | Path,
    sizes: Sequence[tuple[int, int]] | None = None,
    tolerance: float = 1e-4,
    seed: int = 0,
) -> dict[str, Any]:
    """Compare onnxruntime with PyTorch on random images (per size for dynamic models).

    Returns the largest absolute differences of embedding, q and t; raises ``AssertionError``
    when any exceeds ``tolerance`` or a shape differs.
    """
    import onnxruntime as ort

    model = model.eval()
    cfg = model.config
    if sizes is None:
        sizes = DYNAMIC_CHECK_SIZES if cfg.dynamic_input else ((cfg.input_width, cfg.input_height),)
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    enc = ort.InferenceSession(
        str(Path(model_dir) / "encoder.onnx"), opts, providers=["CPUExecutionProvider"]
    )
    head = ort.InferenceSession(
        str(Path(model_dir) / "head.onnx"), opts, providers=["CPUExecutionProvider"]
    )
    g = torch.Generator().manual_seed(seed)
    report: dict[str, Any] = {"sizes": [], "max_abs_diff": 0.0}
    previous: tuple[str, torch.Tensor, np.ndarray] | None = None

    def compare(
        what: str, a: torch.Tensor, b: torch.Tensor, a_ort: np.ndarray, b_ort: np.ndarray
    ) -> dict[str, float]:
        with torch.no_grad():
            q, t = model.head(a, b)
        q_ort, t_ort = head.run(None, {"embedding_a": a_ort, "embedding_b": b_ort})
        diffs = {
            "embedding": float(
                max(np.abs(a_ort - a.numpy()).max(), np.abs(b_ort - b.numpy()).max())
            ),
            "q": float(np.abs(q_ort - q.numpy()).max()),
            "t": float(np.abs(t_ort - t.numpy()).max()),
        }
        worst = max(diffs.values())
        report["max_abs_diff"] = max(report["max_abs_diff"], worst)
        if worst > tolerance:
            raise AssertionError(
                f"at {what}: onnxruntime differs from PyTorch by {diffs} (> {tolerance})"
            )
        return diffs

    for w, h in sizes:
        x = torch.randn(2, 3, h, w, generator=g)
        with torch.no_grad():
            e = model.encoder(x)
        e_ort = enc.run(None, {"image": x.numpy()})[0]
        if e_ort.shape != tuple(e.shape):
            raise AssertionError(
                f"at {w}x{h}: onnxruntime embedding {e_ort.shape}, PyTorch {tuple(e.shape)}"
            )
        diffs = compare(f"{w}x{h}", e[:1], e[1:], e_ort[:1], e_ort[1:])
        report["sizes"].append({"width": w, "height": h, **diffs})
        if previous is not None and e.dim() == 4:
            # maps of two sizes in one pair (a model that takes any size)
            what, e_prev, e_prev_ort = previous
            diffs = compare(f"{what} with {w}x{h}", e_prev, e[1:], e_prev_ort, e_ort[1:])
            report.setdefault("mixed_sizes", []).append({"pair": f"{what}+{w}x{h}", **diffs})
        previous = (f"{w}x{h}", e[:1], e_ort[:1])
    return report


def _resized_config(config: dict[str, Any], size: str) -> dict[str, Any]:
    """A checkpoint's model config for another input size (``WxH`` or ``dynamic``); raises
    ValueError where the architecture's head depends on the size it was built at."""
    if size == "dynamic":
        out = {**config, "dynamic_input": True}
    else:
        try:
            w, h = (int(v) for v in size.lower().split("x"))
        except ValueError:
            raise ValueError("expected WxH (e.g. 227x227) or `dynamic`") from None
        if w < 32 or h < 32:
            raise ValueError("each side must be at least 32 pixels")
        if config.get("head") != "flow":
            raise ValueError(f"only the flow head takes another size, not {config.get('head')!r}")
        out = {**config, "input_width": w, "input_height": h, "dynamic_input": False}
    ModelConfig.from_dict(out)  # the architecture's own checks
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m relpose.train.export``."""
    from relpose.errors import CheckpointError
    from relpose.train.train import load_checkpoint, model_from_checkpoint

    p = argparse.ArgumentParser(
        prog="python -m relpose.train.export",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--checkpoint", required=True, help="best.pt or last.pt of a run")
    p.add_argument("--out", required=True, help="model folder to write")
    p.add_argument(
        "--description", default=None, help="relpose.description (default: from the run)"
    )
    p.add_argument("--fp16", action="store_true", help="store weights as float16 (halves the size)")
    p.add_argument(
        "--input-size",
        default=None,
        metavar="WxH|dynamic",
        help="export for another input size than the run trained at: WxH (flow-head models, "
        "whose head takes any map size) or `dynamic`, any size (SPP and flow-head models; the "
        "core then runs each image at its own size)",
    )
    p.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="parity tolerance (default 1e-4, 2e-2 with --fp16)",
    )
    a = p.parse_args(argv)
    try:
        ck = load_checkpoint(a.checkpoint)
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if a.input_size is not None:
        try:
            ck = {**ck, "config": _resized_config(ck["config"], a.input_size)}
        except ValueError as e:
            print(f"error: {a.checkpoint}: --input-size {a.input_size}: {e}", file=sys.stderr)
            return 1
    model = model_from_checkpoint(ck)
    opts = ck["options"]
    training_data = f"synthetic {opts['sources']} rendered {opts['render_width']}x{opts['render_height']}, seed {opts['seed']}"
    if opts.get("real"):
        training_data += f"; real: {opts['real']} (share {opts.get('real_share')}"
        every = int(opts.get("real_holdout_every", 0))
        training_data += (
            f", every {every}-th view from the first held out)" if every else ", all views)"
        )
    description = a.description or (
        f"{model.config.arch} trained {ck['step']} steps ({ck['pairs']} pairs, {ck['elapsed_s'] / 3600:.1f} h CPU) on {training_data}"
    )
    t_sum = np.asarray(ck["t_sum"], dtype=np.float64)
    extra = {
        "relpose.train_options": json.dumps(opts, sort_keys=True),
        "relpose.train_steps": str(ck["step"]),
        "relpose.train_pairs": str(ck["pairs"]),
    }
    if np.linalg.norm(t_sum) > 0:
        mean_t = t_sum / np.linalg.norm(t_sum)
        extra["relpose.train_mean_t"] = ",".join(f"{v:.6f}" for v in mean_t)
    out = export_model(model, a.out, description, training_data, fp16=a.fp16, extra_metadata=extra)
    if a.fp16:
        # compare against the float16-rounded weights the graph actually holds
        with torch.no_grad():
            for prm in model.parameters():
                if prm.numel() >= 1024:
                    prm.copy_(prm.half().float())
    tol = a.tolerance if a.tolerance is not None else 1e-4
    report = check_parity(model, out, tolerance=tol)
    size_mb = sum(f.stat().st_size for f in out.glob("*.onnx")) / 1e6
    print(json.dumps({"out": str(out), "size_mb": round(size_mb, 2), "parity": report}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
