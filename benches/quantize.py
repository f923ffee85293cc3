"""Writes an int8 copy of a relpose model folder (docs/FORMATS.md): the encoder is quantised
statically (QDQ, per-channel int8 weights, uint8 activations; the CPU's VNNI/AMX run it) with
calibration images prepared by relpose itself; with ``--head`` the head is quantised the same
way, calibrated on the fp32 encoder's embeddings of neighbouring calibration images (pairs
``(i, i+1)`` and ``(i, i+2)``); otherwise it stays fp32. Metadata is kept.

    .venv/bin/python benches/quantize.py MODEL_DIR OUT_DIR --calibration IMAGES_DIR [--count 32] [--head]

Whether an int8 model is worth shipping is decided on accuracy: compare `relpose eval` of both
folders on DTU (target: median ROE within 0.5 degrees of fp32, at least 1.8x faster).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import onnx
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

from relpose import _relpose


class _Images(CalibrationDataReader):
    def __init__(self, images: list[Path], meta: dict[str, str]) -> None:
        width, height = (int(v) for v in meta["relpose.input_size"].split("x"))
        kwargs = {
            "resize": meta["relpose.resize"],
            "shorter": int(meta["relpose.resize_shorter"])
            if "relpose.resize_shorter" in meta
            else None,
        }
        if "relpose.mean" in meta:
            kwargs["mean"] = tuple(float(v) for v in meta["relpose.mean"].split(","))
        if "relpose.std" in meta:
            kwargs["std"] = tuple(float(v) for v in meta["relpose.std"].split(","))
        self._batches = iter(
            [
                {
                    "image": _relpose.prepare_image(
                        _relpose.load_image(p), width, height, **kwargs
                    )[None]
                }
                for p in images
            ]
        )

    def get_next(self) -> dict | None:
        return next(self._batches, None)


class _Embeddings(CalibrationDataReader):
    """Head calibration: fp32 embeddings of neighbouring calibration images."""

    def __init__(self, model_dir: Path, images: list[Path], meta: dict[str, str]) -> None:
        import onnxruntime as ort

        enc = ort.InferenceSession(
            str(model_dir / "encoder.onnx"), providers=["CPUExecutionProvider"]
        )
        reader = _Images(images, meta)
        feats = []
        while (batch := reader.get_next()) is not None:
            feats.append(enc.run(None, batch)[0])
        self._batches = iter(
            [
                {"embedding_a": feats[i], "embedding_b": feats[j]}
                for i in range(len(feats))
                for j in (i + 1, i + 2)
                if j < len(feats)
            ]
        )

    def get_next(self) -> dict | None:
        return next(self._batches, None)


def output_layers(model: onnx.ModelProto) -> list[str]:
    """Names of the nodes from the last Gemm/MatMul/Conv before each graph output to the output:
    kept in float, since uint8 activations round the small raw pose outputs (a translation of
    norm ~0.05) to zero."""
    producer = {o: n for n in model.graph.node for o in n.output}
    keep: list[str] = []
    stack = [o.name for o in model.graph.output]
    while stack:
        node = producer.get(stack.pop())
        if node is None or node.name in keep:
            continue
        keep.append(node.name)
        if node.op_type not in {"Gemm", "MatMul", "Conv"}:
            stack.extend(node.input)
    return keep


def quantize(model_dir: Path, out_dir: Path, images: list[Path], head: bool = False) -> None:
    """Quantises ``model_dir``'s encoder (and with ``head`` its head) into ``out_dir``."""
    src = onnx.load(model_dir / "encoder.onnx")
    meta = {p.key: p.value for p in src.metadata_props}
    if meta.get("relpose.input_size", "dynamic") == "dynamic":
        raise SystemExit("quantize.py needs a fixed input size (relpose.input_size WxH)")
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / "encoder.onnx"
    quantize_static(
        str(model_dir / "encoder.onnx"),
        str(target),
        _Images(images, meta),
        quant_format=QuantFormat.QDQ,
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
    )
    q = onnx.load(target)
    meta["relpose.description"] = meta.get("relpose.description", "") + (
        " (int8 encoder and head)" if head else " (int8 encoder)"
    )
    onnx.helper.set_model_props(q, meta)
    onnx.save(q, target)
    if not head:
        shutil.copy(model_dir / "head.onnx", out_dir / "head.onnx")
        return
    fp32_head = onnx.load(model_dir / "head.onnx")
    for i, node in enumerate(fp32_head.graph.node):  # exclusion goes by node name
        node.name = node.name or f"{node.op_type}_{i}"
    named = out_dir / "head.fp32-named.onnx"
    onnx.save(fp32_head, named)
    try:
        quantize_static(
            str(named),
            str(out_dir / "head.onnx"),
            _Embeddings(model_dir, images, meta),
            nodes_to_exclude=output_layers(fp32_head),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
        )
    finally:
        named.unlink(missing_ok=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("model_dir", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument(
        "--calibration", type=Path, required=True, help="folder of calibration images"
    )
    parser.add_argument("--count", type=int, default=32)
    parser.add_argument("--head", action="store_true", help="quantise the head too")
    args = parser.parse_args()
    images = sorted(
        p for p in args.calibration.iterdir() if p.suffix.lower() in {".png", ".jpg", ".jpeg"}
    )[: args.count]
    quantize(args.model_dir, args.out_dir, images, head=args.head)


if __name__ == "__main__":
    main()
