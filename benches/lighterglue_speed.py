"""Time of the exported LighterGlue per pair (ONNX Runtime, 2 threads) against mutual
nearest neighbours, on XFeat features of two castle views at their stored 1536x1024.

    RELPOSE_SHARED_DATA=../shared/data .venv/bin/python benches/lighterglue_speed.py

The graph is the one the core embeds (models/xfeat/lighterglue.onnx), run through
onnxruntime's Python API with the same threads as ``relpose infer --threads 2``; prints, per
keypoint budget, the matches, the wall time and the process CPU time per pair (the CPU time
is the load-independent figure on a shared machine: wall time on 2 idle cores is about half
of it).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import onnxruntime as ort

from relpose import features, load_image
from relpose import features_export as fe

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RELPOSE_SHARED_DATA") or REPO.parent / "shared" / "data")


def main() -> None:
    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = 2, 1
    model = str(REPO / "models" / "xfeat" / "lighterglue.onnx")
    session = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    images = SHARED / "strecha" / "castle-P30" / "images"
    for top_k in (4096, 2048, 1024):
        xfeat = features.XFeat(top_k=top_k, threads=2)
        fa = xfeat.detect(load_image(images / "0005.jpg"))
        fb = xfeat.detect(load_image(images / "0006.jpg"))
        args = (fa.keypoints, fb.keypoints, fa.descriptors, fb.descriptors)
        sizes = (fa.image_size, fb.image_size)
        fe.run_lighterglue(session, *args, *sizes)  # warm-up
        wall, cpu = time.perf_counter(), time.process_time()
        for _ in range(3):
            matches, _ = fe.run_lighterglue(session, *args, *sizes)
        wall, cpu = (time.perf_counter() - wall) / 3, (time.process_time() - cpu) / 3
        start = time.perf_counter()
        mnn, _ = features.match_descriptors(fa.descriptors, fb.descriptors)
        mnn_ms = (time.perf_counter() - start) * 1e3
        print(
            f"top_k {top_k}: {len(fa)}/{len(fb)} keypoints, LighterGlue {len(matches)} matches "
            f"{wall * 1e3:.0f} ms wall / {cpu * 1e3:.0f} ms CPU; MNN {len(mnn)} matches "
            f"{mnn_ms:.0f} ms wall",
            flush=True,
        )


if __name__ == "__main__":
    main()
