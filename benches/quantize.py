"""Writes an int8 copy of a relpose model folder (docs/FORMATS.md): the encoder is quantised
statically (QDQ, per-channel int8 weights, uint8 activations; the CPU's VNNI/AMX run it) with
calibration images prepared by relpose itself; the head stays fp32; metadata is kept.

    .venv/bin/python benches/quantize.py MODEL_DIR OUT_DIR --calibration IMAGES_DIR [--count 32]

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
            "shorter": int(meta["relpose.resize_shorter"]) if "relpose.resize_shorter" in meta else None,
        }
        if "relpose.mean" in meta:
            kwargs["mean"] = tuple(float(v) for v in meta["relpose.mean"].split(","))
        if "relpose.std" in meta:
            kwargs["std"] = tuple(float(v) for v in meta["relpose.std"].split(","))
        self._batches = iter(
            [{"image": _relpose.prepare_image(_relpose.load_image(p), width, height, **kwargs)[None]} for p in images]
        )

    def get_next(self) -> dict | None:
        return next(self._batches, None)


def quantize(model_dir: Path, out_dir: Path, images: list[Path]) -> None:
    """Quantises ``model_dir``'s encoder into ``out_dir`` (head copied)."""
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
    meta["relpose.description"] = meta.get("relpose.description", "") + " (int8 encoder)"
    onnx.helper.set_model_props(q, meta)
    onnx.save(q, target)
    shutil.copy(model_dir / "head.onnx", out_dir / "head.onnx")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model_dir", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--calibration", type=Path, required=True, help="folder of calibration images")
    parser.add_argument("--count", type=int, default=32)
    args = parser.parse_args()
    images = sorted(p for p in args.calibration.iterdir() if p.suffix.lower() in {".png", ".jpg", ".jpeg"})[: args.count]
    quantize(args.model_dir, args.out_dir, images)


if __name__ == "__main__":
    main()
