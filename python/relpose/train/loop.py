"""The training loop (:func:`train`) and its options (:class:`TrainOptions`): batches, steps,
validation, the log and curves, checkpoints, and resuming a run folder."""

from __future__ import annotations

import csv
import json
import math
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from relpose.train.cache import FeaturePool, OnnxTrunk
from relpose.train.checkpoint import _atomic_save, load_checkpoint, load_exported_weights
from relpose.train.data import (
    DEFAULT_SOURCES,
    InputSpec,
    PairBatch,
    RealPairs,
    StreamState,
    SynthSource,
    SynthStream,
    iter_batches,
    parse_sources,
    validation_set,
)
from relpose.train.losses import pose_errors_deg, pose_loss
from relpose.train.models import (
    EffNetLite0Branch,
    ModelConfig,
    SiamesePoseNet,
    XFeatBranch,
    build_model,
)

LOG_FIELDS = [
    "step",
    "pairs",
    "elapsed_s",
    "pairs_per_s",
    "train_loss",
    "val_loss",
    "val_roe_med",
    "val_rte_med",
    "val_roe_med_textured",
    "val_rte_med_textured",
    "val_roe_med_textureless",
    "val_rte_med_textureless",
]

VAL_SEED_OFFSET = 1_000_003


@dataclass
class TrainOptions:
    """Optimisation and data options (saved with the run; a resumed run keeps them)."""

    batch_size: int = 16
    lr: float = 1e-4
    weight_decay: float = 1e-5
    beta: float = 10.0
    seed: int = 0
    sources: str = ",".join(f"{s.family}:{s.rig}:{s.weight}" for s in DEFAULT_SOURCES)
    render_width: int = 304
    render_height: int = 228
    textureless_share: float = 0.3
    supersample: int = 1
    photo_effects: bool = False
    specular: bool = False
    augment: bool = True
    val_pairs_per_source: int = 64
    freeze_blocks: int = 0
    freeze_bn: bool = True
    cache_blocks: int = 0
    pool_pairs: int = 20000
    reuse: int = 4
    trunk_runtime: str = "onnxruntime"
    real: str = ""
    real_share: float = 0.2
    real_min_overlap: float = 0.5
    real_holdout_every: int = 0
    holdout_scenes: str = ""
    init_model: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        return dict(self.__dict__)


def input_spec(config: ModelConfig) -> InputSpec:
    """The input policy of a model (what export writes into the metadata)."""
    return InputSpec(
        config.input_width, config.input_height, "squash", None, config.mean, config.std
    )


def freeze(model: SiamesePoseNet, blocks: int) -> None:
    """Stop gradients through the first ``blocks`` stages of the branch (speed, and keeps the
    pretrained low-level filters): EfficientNet stem + ``blocks`` MBConv blocks, or the first
    ``blocks`` AlexNet convolutions."""
    branch = model.encoder.branch
    if blocks <= 0:
        return
    if isinstance(branch, EffNetLite0Branch):
        modules: list[nn.Module] = [branch._conv_stem, branch._bn0, *list(branch._blocks)[:blocks]]
    elif isinstance(branch, XFeatBranch):
        modules = [branch.backbone]
    else:
        modules = list(branch.convs())[:blocks]  # type: ignore[operator]
    for m in modules:
        for p in m.parameters():
            p.requires_grad_(False)


def set_train_mode(model: SiamesePoseNet, freeze_bn: bool) -> None:
    """Training mode, with batch norms kept in eval mode (ImageNet statistics) if asked."""
    model.train()
    if freeze_bn:
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()


@torch.no_grad()
def evaluate_batch(
    model: SiamesePoseNet, val: PairBatch, beta: float, batch_size: int = 32, start: int = 0
) -> dict[str, float]:
    """Validation loss and median ROE/RTE (all, textured, textureless) on held-out pairs
    (images, or trunk features after ``start`` branch stages)."""
    model.eval()
    qs, ts, losses = [], [], []
    for b in iter_batches(val, batch_size):
        q, t = model(b.image_a.float(), b.image_b.float(), start)
        losses.append(float(pose_loss(q, t, b.q, b.t, beta)) * len(b))
        qs.append(q.numpy())
        ts.append(t.numpy())
    roe, rte = pose_errors_deg(np.concatenate(qs), np.concatenate(ts), val.q.numpy(), val.t.numpy())
    tex = val.textured.numpy()
    out = {
        "val_loss": sum(losses) / len(val),
        "val_roe_med": float(np.median(roe)),
        "val_rte_med": float(np.median(rte)),
    }
    for name, mask in (("textured", tex), ("textureless", ~tex)):
        out[f"val_roe_med_{name}"] = float(np.median(roe[mask])) if mask.any() else math.nan
        out[f"val_rte_med_{name}"] = float(np.median(rte[mask])) if mask.any() else math.nan
    return out


def plot_curves(log_path: Path, out_path: Path) -> None:
    """Training loss and validation medians against the step, from ``log.csv``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with log_path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return

    def col(name: str) -> tuple[list[int], list[float]]:
        xs, ys = [], []
        for r in rows:
            if r.get(name) not in (None, "", "nan"):
                xs.append(int(r["step"]))
                ys.append(float(r[name]))
        return xs, ys

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name in ("train_loss", "val_loss"):
        axes[0].plot(*col(name), label=name)
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("loss")
    axes[0].legend()
    for name in (
        "val_roe_med",
        "val_rte_med",
        "val_roe_med_textureless",
        "val_rte_med_textureless",
    ):
        axes[1].plot(*col(name), label=name)
    axes[1].set_xlabel("step")
    axes[1].set_ylabel("median error (deg)")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(out_path, dpi=90)
    plt.close(fig)


def without_held_out_scenes(dirs: list[str], held_out: list[str]) -> list[str]:
    """``dirs`` without the scenes named in ``held_out`` (a scene's folder name or its path as
    given). Every name must match one of ``dirs``: a typo must not silently train on the scene
    it meant to hold out."""
    keep = []
    matched: set[str] = set()
    for d in dirs:
        path = Path(d)
        names = {d, str(path), path.name, path.resolve().name}
        hit = names & set(held_out)
        matched |= hit
        if not hit:
            keep.append(d)
    missing = [n for n in held_out if n not in matched]
    if missing:
        raise ValueError(
            f"--holdout-scene {', '.join(missing)} names none of the --real scenes "
            f"({', '.join(Path(d).name for d in dirs) or 'none given'})"
        )
    return keep


def train(
    run_dir: str | Path,
    config: ModelConfig,
    options: TrainOptions,
    max_steps: int | None = None,
    max_minutes: float | None = None,
    checkpoint_minutes: float = 5.0,
    val_minutes: float = 10.0,
    val_steps: int | None = None,
    threads: int = 2,
    init: str | None = None,
    progress: bool = True,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train (or resume) the run in ``run_dir``; returns the last validation record.

    A resumed run keeps its saved model config and options, except the options named in
    ``overrides`` (e.g. ``{"lr": 3e-4, "reuse": 8}`` from flags given on the command line)."""
    torch.set_num_threads(threads)
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    last_path = run / "last.pt"
    resumed = last_path.exists()
    ck: dict[str, Any] | None = None
    if resumed:
        ck = load_checkpoint(last_path)
        saved_config = ModelConfig.from_dict(ck["config"])
        if saved_config != config:
            print(
                f"resuming {run}: using the saved model config {saved_config.arch}", file=sys.stderr
            )
        config = saved_config
        options = TrainOptions(**{**ck["options"], **(overrides or {})})
        if overrides:
            print(f"resuming {run} with {overrides}", file=sys.stderr)
    torch.manual_seed(options.seed)
    model = build_model(
        ModelConfig.from_dict(
            {**config.to_dict(), "pretrained": config.pretrained and not resumed}
        ),
        init=None if resumed else init,
    )
    model.config = config
    if options.init_model and not resumed:
        copied = load_exported_weights(model, options.init_model)
        print(f"initialised {len(copied)} tensors from {options.init_model}", file=sys.stderr)
    freeze(model, max(options.freeze_blocks, options.cache_blocks))
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=options.lr, weight_decay=options.weight_decay)
    step, pairs, elapsed, best = 0, 0, 0.0, math.inf
    t_sum = np.zeros(3)
    state = StreamState()
    if ck is not None:
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        for group in opt.param_groups:
            group["lr"], group["weight_decay"] = options.lr, options.weight_decay
        step, pairs, elapsed, best = ck["step"], ck["pairs"], ck["elapsed_s"], ck["best_score"]
        t_sum = np.asarray(ck["t_sum"], dtype=np.float64)
        state = StreamState(dict(ck["stream"]["next_index"]), int(ck["stream"]["draws"]))
        torch.set_rng_state(ck["torch_rng"])
    (run / "config.json").write_text(
        json.dumps({"model": config.to_dict(), "options": options.to_dict()}, indent=2)
    )

    spec = input_spec(config)
    sources: tuple[SynthSource, ...] = parse_sources(options.sources)
    render = (options.render_width, options.render_height)
    val = validation_set(
        sources,
        spec,
        options.val_pairs_per_source,
        options.seed + VAL_SEED_OFFSET,
        render,
        options.textureless_share,
        options.supersample,
    )
    real_dirs = [d for d in options.real.split(",") if d]
    held = [n for n in options.holdout_scenes.split(",") if n]
    real_dirs = without_held_out_scenes(real_dirs, held)
    real = (
        RealPairs(
            real_dirs,
            options.real_min_overlap,
            options.real_share,
            options.real_holdout_every,
        )
        if real_dirs
        else None
    )
    stream = SynthStream(
        sources,
        spec,
        options.batch_size,
        options.seed,
        render,
        options.textureless_share,
        augment=options.augment,
        state=state,
        real=real,
        supersample=options.supersample,
        photo_effects=options.photo_effects,
        specular=options.specular,
    )
    start_stage = options.cache_blocks
    pool: FeaturePool | None = None
    if start_stage > 0:
        runtime = None
        if options.trunk_runtime == "onnxruntime":
            runtime = OnnxTrunk(
                model, start_stage, run / "trunk.onnx", threads, check=val.image_a[:4]
            )
        elif options.trunk_runtime != "torch":
            raise ValueError(
                f"trunk runtime must be onnxruntime or torch, got {options.trunk_runtime!r}"
            )
        pool = FeaturePool(model, start_stage, options.pool_pairs, run / "cache", runtime=runtime)
        loaded = pool.load()
        if loaded:
            print(f"feature pool refilled with {loaded} cached pairs", file=sys.stderr)
        val = pool.to_features(val)
    sample_rng = np.random.default_rng([options.seed, 104729, step])

    def batches() -> Iterator[tuple[PairBatch, PairBatch | None]]:
        """(batch to step on, newly rendered batch or None)."""
        for new in stream:
            if pool is None:
                yield new, new
                continue
            pool.add(new)
            for r in range(max(1, options.reuse)):
                yield pool.sample(options.batch_size, sample_rng), (new if r == 0 else None)

    log_path = run / "log.csv"
    new_log = not log_path.exists()
    log_file = log_path.open("a", newline="")
    writer = csv.DictWriter(log_file, fieldnames=LOG_FIELDS)
    if new_log:
        writer.writeheader()

    stop = {"flag": False}

    def _on_signal(signum: int, _frame: Any) -> None:
        stop["flag"] = True

    old_handlers = (
        {s: signal.signal(s, _on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        if _main_thread()
        else {}
    )

    def checkpoint(path: Path) -> None:
        _atomic_save(
            {
                "config": config.to_dict(),
                "options": options.to_dict(),
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "pairs": pairs,
                "elapsed_s": elapsed,
                "best_score": best,
                "t_sum": t_sum.tolist(),
                "stream": {
                    "next_index": stream.consumed.next_index,
                    "draws": stream.consumed.draws,
                },
                "torch_rng": torch.get_rng_state(),
            },
            path,
        )

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=max_steps,
            initial=step,
            unit="step",
            mininterval=5 if sys.stderr.isatty() else 60,
            dynamic_ncols=True,
        )
    start_wall = time.monotonic()
    elapsed_base = elapsed
    last_ck = last_val = start_wall
    window_loss, window_n, window_pairs, window_t = 0.0, 0, 0, time.monotonic()
    record: dict[str, Any] = {}
    try:
        if max_steps is not None and step >= max_steps:
            print(f"{run}: at step {step} already (--steps {max_steps})", file=sys.stderr)
            return record
        for batch, new in batches():
            set_train_mode(model, options.freeze_bn)
            q, t = model(batch.image_a, batch.image_b, start_stage)
            loss = pose_loss(q, t, batch.q, batch.t, options.beta)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            if new is not None:
                pairs += len(new)
                t_sum += new.t.double().sum(0).numpy()
                window_pairs += len(new)
            loss_value = float(loss.detach())
            window_loss += loss_value
            window_n += 1
            now = time.monotonic()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss_value:.3f}", refresh=False)
            done = (
                (max_steps is not None and step >= max_steps)
                or (max_minutes is not None and now - start_wall >= max_minutes * 60)
                or stop["flag"]
            )
            due_val = (val_steps is not None and step % val_steps == 0) or (
                val_steps is None and now - last_val >= val_minutes * 60
            )
            if due_val or done:
                elapsed = elapsed_base + (now - start_wall)
                rate = window_pairs / max(now - window_t, 1e-9)
                record = {
                    "step": step,
                    "pairs": pairs,
                    "elapsed_s": round(elapsed, 1),
                    "pairs_per_s": round(rate, 2),
                    "train_loss": window_loss / max(window_n, 1),
                }
                record.update(evaluate_batch(model, val, options.beta, start=start_stage))
                writer.writerow(
                    {k: (f"{v:.5g}" if isinstance(v, float) else v) for k, v in record.items()}
                )
                log_file.flush()
                score = record["val_roe_med"] + record["val_rte_med"]
                if score < best:
                    best = score
                    checkpoint(run / "best.pt")
                plot_curves(log_path, run / "curves.png")
                if bar is not None:
                    bar.write(
                        f"step {step}: train {record['train_loss']:.3f} val {record['val_loss']:.3f} "
                        f"ROE {record['val_roe_med']:.2f} RTE {record['val_rte_med']:.2f} ({rate:.1f} pairs/s)"
                    )
                window_loss, window_n, window_pairs = 0.0, 0, 0
                window_t = last_val = time.monotonic()
            if done or time.monotonic() - last_ck >= checkpoint_minutes * 60:
                if pool is not None:
                    pool.flush()
                elapsed = elapsed_base + (time.monotonic() - start_wall)
                checkpoint(last_path)
                last_ck = time.monotonic()
            if done:
                break
    finally:
        stream.close()
        log_file.close()
        if bar is not None:
            bar.close()
        for s, h in old_handlers.items():
            signal.signal(s, h)
    return record


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
