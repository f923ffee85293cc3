"""Inference benchmarks that print measured ratios in one run.

1. End-to-end pairs/s of ``relpose infer --pairs`` (Rust + ONNX Runtime, Siamese cache) against
   PyTorch eager running the same weights with the same algorithm (decode with PIL, resize,
   normalise, encode each distinct image once in batches, head on pairs in batches) on the same
   number of threads.
2. The encoder alone: ONNX Runtime against PyTorch eager, and its achieved GFLOP/s as a share of
   the CPU's fp32 peak (cores x 64 FLOP/cycle with AVX-512 FMA x clock).
3. All pairs of a 49-image scan with the cache against naive per-pair inference (``--no-cache``;
   the naive run covers a subset of the pairs and its per-pair time is scaled to all pairs,
   since every naive pair costs the same).
4. Cold start of a single ``relpose infer a b``.
5. Peak memory of one pair at 1600x1200 with a dynamic-size model.
6. An int8-quantised encoder (``benches/quantize.py``) against fp32.

The network is a paper-sized AlexNet-style Siamese net (conv 96-256-384-384-256 on 227x227,
flattened 256x6x6 embeddings, a 1024-unit head), randomly initialised: speed does not depend on
the weights. Run from the repository root after ``cargo build --release -p relpose-cli``:

    .venv/bin/python benches/infer_vs_torch.py --threads 2
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from PIL import Image
from torch import nn

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "fixtures"))

if TYPE_CHECKING:
    from make_tiny_model import Siamese

ALEXNET = [
    (96, 11, 4, 0, (3, 2)),
    (256, 5, 1, 2, (3, 2)),
    (384, 3, 1, 1, None),
    (384, 3, 1, 1, None),
    (256, 3, 1, 1, (3, 2)),
]
MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
SIZE = 227


class TorchSiamese(nn.Module):
    """The same network in PyTorch, with the weights of a :class:`Siamese`."""

    def __init__(self, m: Siamese) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for c in m.convs:
            conv = nn.Conv2d(
                c.weight.shape[1],
                c.weight.shape[0],
                c.weight.shape[2],
                stride=c.stride,
                padding=c.pad,
            )
            conv.weight.data = torch.from_numpy(c.weight.copy())
            conv.bias.data = torch.from_numpy(c.bias.copy())
            layers += [conv, nn.ReLU()]
            if c.pool is not None:
                layers.append(nn.MaxPool2d(c.pool[0], c.pool[1]))
        self.encoder = nn.Sequential(*layers, nn.Flatten())
        hidden: list[nn.Module] = []
        for d in m.hidden:
            lin = nn.Linear(d.weight.shape[1], d.weight.shape[0])
            lin.weight.data = torch.from_numpy(d.weight.copy())
            lin.bias.data = torch.from_numpy(d.bias.copy())
            hidden += [lin, nn.ReLU()]
        self.hidden = nn.Sequential(*hidden)
        self.q = nn.Linear(m.q.weight.shape[1], 4)
        self.q.weight.data, self.q.bias.data = (
            torch.from_numpy(m.q.weight.copy()),
            torch.from_numpy(m.q.bias.copy()),
        )
        self.t = nn.Linear(m.t.weight.shape[1], 3)
        self.t.weight.data, self.t.bias.data = (
            torch.from_numpy(m.t.weight.copy()),
            torch.from_numpy(m.t.bias.copy()),
        )

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def head(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.hidden(torch.cat([a, b], dim=1))
        return self.q(h), self.t(h)


def encoder_macs(m: Siamese, size: int) -> int:
    """Multiply-accumulates of the encoder for one image."""
    macs, w = 0, size
    for c in m.convs:
        k = c.weight.shape[2]
        w = (w + 2 * c.pad - k) // c.stride + 1
        macs += w * w * c.weight.shape[0] * c.weight.shape[1] * k * k
        if c.pool is not None:
            w = (w - c.pool[0]) // c.pool[1] + 1
    return macs


def prepare_pil(path: Path) -> np.ndarray:
    img = Image.open(path).convert("RGB").resize((SIZE, SIZE), Image.BILINEAR)
    x = (np.asarray(img, np.float32) / 255.0 - MEAN) / STD
    return x.transpose(2, 0, 1)


def torch_pairs(
    model: TorchSiamese, paths: list[Path], pairs: list[tuple[int, int]], batch: int
) -> tuple[float, np.ndarray, np.ndarray]:
    """The cached pipeline in PyTorch eager; returns (seconds, q, t)."""
    start = time.perf_counter()
    used = sorted({i for p in pairs for i in p})
    emb: dict[int, torch.Tensor] = {}
    with torch.inference_mode():
        for k in range(0, len(used), batch):
            chunk = used[k : k + batch]
            x = torch.from_numpy(np.stack([prepare_pil(paths[i]) for i in chunk]))
            for i, e in zip(chunk, model.encode(x), strict=True):
                emb[i] = e
        qs, ts = [], []
        for k in range(0, len(pairs), batch * 8):
            chunk = pairs[k : k + batch * 8]
            q, t = model.head(
                torch.stack([emb[a] for a, _ in chunk]), torch.stack([emb[b] for _, b in chunk])
            )
            qs.append(q.numpy())
            ts.append(t.numpy())
    return time.perf_counter() - start, np.concatenate(qs), np.concatenate(ts)


def run_relpose(args: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    p = subprocess.run(args, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if p.returncode != 0:
        raise SystemExit(f"relpose failed: {p.stderr.strip()}")
    return wall, p.stderr


def run_seconds(stderr: str) -> float:
    m = re.search(r"in ([0-9.]+) s", stderr)
    if m is None:
        raise SystemExit(f"unexpected relpose output: {stderr}")
    return float(m.group(1))


def stages(stderr: str) -> str:
    """The decoding / encoder / head seconds of `relpose infer --pairs`'s summary line."""
    m = re.search(r"decoding ([0-9.]+) s, encoder ([0-9.]+) s, head ([0-9.]+) s", stderr)
    return (
        "?"
        if m is None
        else f"decoding {m.group(1)} s, encoder {m.group(2)} s, head {m.group(3)} s"
    )


def list_runs(cmd: list[str], repeats: int) -> tuple[list[float], list[float], list[str]]:
    """Process wall seconds, run seconds and stage splits of ``repeats`` runs of ``cmd``."""
    walls, runs, splits = [], [], []
    for _ in range(repeats):
        wall, err = run_relpose(cmd)
        walls.append(wall)
        runs.append(run_seconds(err))
        splits.append(stages(err))
    return walls, runs, splits


def cpu_ghz() -> float:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                return float(line.split(":")[1]) / 1000
    except OSError:
        pass
    return float("nan")


def torch_process(net_path: Path, pairs_path: Path, out: Path, threads: int, batch: int) -> None:
    """What a PyTorch user runs end to end: a fresh process that imports torch, loads the
    saved network, runs the pair list and writes the estimates (timed from outside)."""
    torch.set_num_threads(threads)
    net = torch.load(net_path, weights_only=False).eval()
    listed = json.loads(pairs_path.read_text())
    paths = sorted({Path(p[k]) for p in listed for k in ("image_a", "image_b")})
    index = {p: i for i, p in enumerate(paths)}
    pairs = [(index[Path(p["image_a"])], index[Path(p["image_b"])]) for p in listed]
    _, q, t = torch_pairs(net, paths, pairs, batch)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    out.write_text(
        json.dumps(
            [
                {
                    "image_a": p["image_a"],
                    "image_b": p["image_b"],
                    "q": qq.tolist(),
                    "t": tt.tolist(),
                }
                for p, qq, tt in zip(listed, q, t, strict=True)
            ]
        )
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--torch-process":
        net_path, pairs_path, out, threads, batch = sys.argv[2:7]
        torch_process(Path(net_path), Path(pairs_path), Path(out), int(threads), int(batch))
        return
    import onnxruntime as ort
    from make_tiny_model import random_siamese, write_model

    from relpose import metrics

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--images",
        type=Path,
        default=Path(os.environ.get("RELPOSE_DATA", "/work/shared/data"))
        / "dtu_scan24_384"
        / "images",
    )
    parser.add_argument(
        "--relpose",
        type=Path,
        default=Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target")) / "release" / "relpose",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--naive-pairs",
        type=int,
        default=98,
        help="pairs the naive run covers (scaled to all pairs)",
    )
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--skip-int8", action="store_true", help="skip the int8 section")
    parser.add_argument(
        "--skip-memory", action="store_true", help="skip the 1600x1200 peak-memory run"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    paths = sorted(args.images.glob("*.png"))[:49]
    pairs = [(a, b) for a in range(len(paths)) for b in range(a + 1, len(paths))]
    print(
        f"{len(paths)} images, {len(pairs)} pairs, {args.threads} threads, torch {torch.__version__}, onnxruntime {ort.__version__}"
    )
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")

    work = Path(tempfile.mkdtemp(prefix="relpose-bench-"))
    siamese = random_siamese(np.random.default_rng(0), SIZE, SIZE, ALEXNET, "flatten", [1024])
    siamese.metadata = {
        "relpose.format": "1",
        "relpose.arch": "alexnet-random",
        "relpose.input_size": f"{SIZE}x{SIZE}",
        "relpose.resize": "squash",
        "relpose.mean": "0.485,0.456,0.406",
        "relpose.std": "0.229,0.224,0.225",
        "relpose.description": "random AlexNet-style weights for benchmarks",
    }
    model_dir = work / "alexnet"
    write_model(model_dir, siamese, SIZE, SIZE)
    net = TorchSiamese(siamese).eval()
    pair_list = work / "pairs.json"
    pair_list.write_text(
        json.dumps([{"image_a": str(paths[a]), "image_b": str(paths[b])} for a, b in pairs])
    )
    base = [
        str(args.relpose),
        "infer",
        "--method",
        "cnn",
        "--model",
        str(model_dir),
        "--threads",
        str(args.threads),
        "--batch",
        str(args.batch),
    ]

    # 1. End to end, cached, both sides.
    out = work / "est.json"
    rust_wall, rust_run, rust_split = list_runs(
        [*base, "--pairs", str(pair_list), "--out", str(out)], args.repeats
    )
    torch_s = []
    for _ in range(args.repeats):
        s, q_torch, t_torch = torch_pairs(net, paths, pairs, args.batch)
        torch_s.append(s)
    recs = json.loads(out.read_text())
    q_rust = np.array([r["q"] for r in recs])
    t_rust = np.array([r["t"] for r in recs])
    qn = q_torch / np.linalg.norm(q_torch, axis=1, keepdims=True)
    tn = t_torch / np.linalg.norm(t_torch, axis=1, keepdims=True)
    # Angles between the two engines' outputs (the core's metrics; q and -q are the same rotation).
    d_rot = metrics.rotation_errors_deg(qn.astype(np.float64), q_rust)
    d_dir = metrics.translation_angle_errors_deg(tn.astype(np.float64), t_rust)
    # PyTorch end to end in a fresh process, as relpose is measured: interpreter start,
    # imports, loading the saved network, the run, writing the estimates.
    net_path = work / "torch_net.pt"
    torch.save(net, net_path)
    torch_cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--torch-process",
        str(net_path),
        str(pair_list),
        str(work / "torch_est.json"),
        str(args.threads),
        str(args.batch),
    ]
    torch_wall = [run_relpose(torch_cmd)[0] for _ in range(args.repeats)]
    rw, rr, ts = min(rust_wall), min(rust_run), min(torch_s)
    tw = min(torch_wall)
    print(f"\n1. end to end, all pairs, Siamese cache on both sides (best of {args.repeats})")
    print(
        f"   relpose infer --pairs : {len(pairs) / rw:8.1f} pairs/s  ({rw:.2f} s wall incl. process start and model load; {len(pairs) / rr:.1f} pairs/s in the run)"
    )
    print(f"   relpose run stages    : {'; '.join(rust_split)}")
    print(
        f"   PyTorch eager         : {len(pairs) / tw:8.1f} pairs/s  ({tw:.2f} s wall of a fresh process: start, import torch, load, run, write; {len(pairs) / ts:.1f} pairs/s in the run, {ts:.2f} s)"
    )
    print(
        f"   ratio relpose / torch : {tw / rw:8.2f}x process against process, {ts / rr:.2f}x run against run ({ts / rw:.2f}x relpose's whole process against torch's run alone)"
    )
    print(
        f"   relpose vs torch outputs: rotation differs by median {np.median(d_rot):.3f} / max {d_rot.max():.3f} deg, "
        f"translation by median {np.median(d_dir):.3f} / max {d_dir.max():.3f} deg "
        "(the resizers round 1 grey level apart on some pixels; random weights amplify it)"
    )

    # 2. Encoder alone.
    x = torch.from_numpy(np.stack([prepare_pil(p) for p in paths[: args.batch]]))
    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(
        str(model_dir / "encoder.onnx"), so, providers=["CPUExecutionProvider"]
    )
    xn = x.numpy()
    sess.run(None, {"image": xn})

    def best(f, n=5) -> float:
        times = []
        for _ in range(n):
            s = time.perf_counter()
            f()
            times.append(time.perf_counter() - s)
        return min(times)

    t_ort = best(lambda: sess.run(None, {"image": xn}))
    with torch.inference_mode():
        net.encode(x)
        t_pt = best(lambda: net.encode(x))
    macs = encoder_macs(siamese, SIZE)
    gflops = 2 * macs * args.batch / t_ort / 1e9
    ghz = cpu_ghz()
    peak = args.threads * 64 * ghz
    print(f"\n2. encoder alone, batch {args.batch} (best of 5)")
    print(
        f"   onnxruntime : {args.batch / t_ort:7.1f} images/s, {gflops:.1f} GFLOP/s ({2 * macs / 1e9:.2f} GFLOP per image)"
    )
    print(f"   torch eager : {args.batch / t_pt:7.1f} images/s")
    print(f"   ratio       : {t_pt / t_ort:7.2f}x")
    print(
        f"   share of fp32 peak ({args.threads} cores x 64 FLOP/cycle x {ghz:.2f} GHz = {peak:.0f} GFLOP/s): {100 * gflops / peak:.0f}%"
    )

    # 3. Cached vs naive.
    sub = work / "pairs_sub.json"
    sub.write_text(json.dumps(json.loads(pair_list.read_text())[: args.naive_pairs]))
    _, err = run_relpose(
        [*base, "--no-cache", "--pairs", str(sub), "--out", str(work / "naive.json")]
    )
    naive_per_pair = run_seconds(err) / args.naive_pairs
    naive_all = naive_per_pair * len(pairs)
    print("\n3. all pairs of a 49-image scan: cache vs naive per-pair inference")
    print(f"   cached run          : {rr:.2f} s for {len(pairs)} pairs ({len(paths)} encodings)")
    print(
        f"   naive (--no-cache)  : {naive_per_pair * 1e3:.1f} ms/pair over {args.naive_pairs} pairs -> {naive_all:.1f} s for all {len(pairs)} ({2 * len(pairs)} encodings)"
    )
    print(f"   ratio naive / cached: {naive_all / rr:.1f}x")

    # 4. Cold start of one pair.
    a, b = str(paths[0]), str(paths[1])
    cold_default = statistics.median(
        run_relpose(
            [str(args.relpose), "infer", "--method", "cnn", a, b, "--threads", str(args.threads)]
        )[0]
        for _ in range(5)
    )
    cold_alex = statistics.median(run_relpose([*base[:2], a, b, *base[2:]])[0] for _ in range(5))
    print("\n4. cold start of `relpose infer a.png b.png` (median of 5, wall)")
    print(f"   embedded default model : {cold_default:.3f} s")
    print(
        f"   AlexNet-size model dir : {cold_alex:.3f} s (loads {sum(f.stat().st_size for f in model_dir.iterdir()) / 1e6:.0f} MB of ONNX)"
    )

    def session_s(path: Path, prepack: bool) -> float:
        so = ort.SessionOptions()
        so.intra_op_num_threads = args.threads
        so.add_session_config_entry("session.disable_prepacking", "0" if prepack else "1")
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
            times.append(time.perf_counter() - t0)
        return min(times)

    head_mb = (model_dir / "head.onnx").stat().st_size / 1e6
    print(
        f"   of which creating the {head_mb:.0f} MB head session (onnxruntime from Python, best of 3): "
        f"{session_s(model_dir / 'head.onnx', True):.3f} s, {session_s(model_dir / 'head.onnx', False):.3f} s without weight prepacking"
    )

    # 5. Peak memory at 1600x1200 with a dynamic-size model.
    if not args.skip_memory:
        big = work / "big.png"
        Image.open(paths[0]).convert("RGB").resize((1600, 1200), Image.BICUBIC).save(big)
        dyn = random_siamese(np.random.default_rng(1), 1600, 1200, ALEXNET, "gap", [1024])
        dyn.metadata = {
            **siamese.metadata,
            "relpose.arch": "alexnet-gap-random",
            "relpose.input_size": "dynamic",
        }
        dyn_dir = work / "alexnet_dynamic"
        write_model(dyn_dir, dyn, None, None)
        cmd = [
            "/usr/bin/time",
            "-f",
            "%M %e",
            str(args.relpose),
            "infer",
            "--method",
            "cnn",
            str(big),
            str(big),
            "--model",
            str(dyn_dir),
            "--threads",
            str(args.threads),
        ]
        p = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if p.returncode != 0:
            raise SystemExit(f"relpose failed: {p.stderr.strip()}")
        kb, secs = p.stderr.strip().splitlines()[-1].split()
        print(
            "\n5. one pair at 1600x1200 with a dynamic-size model (AlexNet convs, global pooling: a one-level SPP)"
        )
        print(f"   peak RSS {int(kb) / 1024:.0f} MiB, wall {float(secs):.2f} s")
    # 6. int8 (static QDQ, calibrated on 16 images of the scan): encoder only, then both parts.
    if not args.skip_int8:
        from quantize import quantize

        so8 = ort.SessionOptions()
        so8.intra_op_num_threads = args.threads
        for label, with_head in (
            ("encoder int8, head fp32", False),
            ("encoder and head int8", True),
        ):
            int8_dir = work / f"alexnet_int8_{int(with_head)}"
            quantize(model_dir, int8_dir, paths[:16], head=with_head)
            out8 = work / "est8.json"
            walls8, runs8, _ = list_runs(
                [
                    str(args.relpose),
                    "infer",
                    "--method",
                    "cnn",
                    "--model",
                    str(int8_dir),
                    "--threads",
                    str(args.threads),
                    "--batch",
                    str(args.batch),
                    "--pairs",
                    str(pair_list),
                    "--out",
                    str(out8),
                ],
                args.repeats,
            )
            r8 = json.loads(out8.read_text())
            q8, t8 = np.array([r["q"] for r in r8]), np.array([r["t"] for r in r8])
            rot8 = metrics.rotation_errors_deg(q8, q_rust)
            dir8 = metrics.translation_angle_errors_deg(t8, t_rust)
            sess8 = ort.InferenceSession(
                str(int8_dir / "encoder.onnx"), so8, providers=["CPUExecutionProvider"]
            )
            sess8.run(None, {"image": xn})
            t8_enc = best(lambda s=sess8: s.run(None, {"image": xn}))
            print(f"\n6. int8, {label} (static QDQ, per-channel)")
            print(
                f"   encoder alone : {args.batch / t8_enc:7.1f} images/s, {t_ort / t8_enc:.2f}x fp32"
            )
            print(
                f"   relpose infer --pairs run: {len(pairs) / min(runs8):.1f} pairs/s, {rr / min(runs8):.2f}x fp32, {ts / min(runs8):.2f}x torch fp32 run; process {tw / min(walls8):.2f}x torch fp32 process"
            )
            print(
                f"   int8 vs fp32 estimates: rotation median {np.median(rot8):.2f} / max {rot8.max():.2f} deg, translation median {np.median(dir8):.2f} deg"
            )
        print(
            "   (random weights here; the accuracy check on the trained model is in benches/README.md)"
        )

        # 7. The shipped model and its int8 copy (encoder and head), calibrated on the synthetic
        # demo scan so that no test image is used; accuracy: models/MODEL_CARD.md.
        shipped = REPO / "models" / "default"
        shipped8 = work / "default_int8"
        calibration = sorted((REPO / "data" / "demo_scan" / "Rectified" / "scan1").glob("*.png"))[
            :32
        ]
        quantize(shipped, shipped8, calibration, head=True)
        print("\n7. the shipped model (models/default) and its int8 copy, all pairs, run only")
        for label, folder in (("fp32", shipped), ("int8", shipped8)):
            cmd = [
                str(args.relpose),
                "infer",
                "--method",
                "cnn",
                "--model",
                str(folder),
                "--threads",
                str(args.threads),
                "--pairs",
                str(pair_list),
                "--out",
                str(work / "est_shipped.json"),
            ]
            _, runs_s, splits = list_runs(cmd, args.repeats)
            cold = statistics.median(
                run_relpose(
                    [
                        str(args.relpose),
                        "infer",
                        "--method",
                        "cnn",
                        "--model",
                        str(folder),
                        a,
                        b,
                        "--threads",
                        str(args.threads),
                    ]
                )[0]
                for _ in range(5)
            )
            print(
                f"   {label}: runs {', '.join(f'{r:.2f}' for r in runs_s)} s ({'; '.join(splits)}); cold start {cold:.3f} s"
            )
    print(f"\nload average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
