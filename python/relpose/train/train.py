"""Training loop: ``python -m relpose.train --run runs/NAME [options]``.

Trains a Siamese pose network on synthetic pairs rendered on the fly (and optionally real
scenes), with the paper's loss ``||t_hat - t|| + beta ||q_hat - q||`` and Adam. Everything lives
in the run folder: ``config.json``, ``last.pt`` (written every few minutes and on exit; a run
started again on the same folder resumes from it), ``best.pt`` (best validation score),
``log.csv`` and ``curves.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from relpose.errors import CheckpointError
from relpose.train.checkpoint import _atomic_save as _atomic_save  # tests import it from here
from relpose.train.checkpoint import (
    load_checkpoint,
    load_exported_weights,
    model_from_checkpoint,
)
from relpose.train.loop import (
    LOG_FIELDS,
    VAL_SEED_OFFSET,
    TrainOptions,
    evaluate_batch,
    freeze,
    input_spec,
    plot_curves,
    set_train_mode,
    train,
    without_held_out_scenes,
)
from relpose.train.models import ModelConfig

__all__ = [
    "LOG_FIELDS",
    "RESUME_OVERRIDES",
    "VAL_SEED_OFFSET",
    "TrainOptions",
    "evaluate_batch",
    "explicit_overrides",
    "freeze",
    "input_spec",
    "load_checkpoint",
    "load_exported_weights",
    "main",
    "model_from_checkpoint",
    "parse_args",
    "plot_curves",
    "set_train_mode",
    "train",
    "without_held_out_scenes",
]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options of ``python -m relpose.train``."""
    d, o = ModelConfig(), TrainOptions()
    p = argparse.ArgumentParser(
        prog="python -m relpose.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--run", required=True, help="run folder (resumed if it holds last.pt)")
    p.add_argument(
        "--branch",
        default=d.branch,
        help="cnnA, cnnB, cnnAspp, cnnBspp, effnet16, effnet32, xfeat16",
    )
    p.add_argument("--head", default=d.head, help="linear (the paper's), mlp, corr, flow")
    p.add_argument("--plan", default=d.plan, help="AlexNet channel plan: paper or torchvision")
    p.add_argument(
        "--init",
        default=None,
        help="local AlexNet weights (state dict or .npz) for the AlexNet branches",
    )
    p.add_argument("--width", type=int, default=d.input_width, help="network input width")
    p.add_argument("--height", type=int, default=d.input_height, help="network input height")
    p.add_argument(
        "--reduce",
        type=int,
        default=d.reduce,
        help="channels after the per-image 1x1 reduction (mlp, corr)",
    )
    p.add_argument(
        "--hidden", type=int, default=d.hidden, help="hidden units of the mlp/corr heads"
    )
    p.add_argument("--no-pretrained", action="store_true", help="random EfficientNet weights")
    p.add_argument(
        "--dynamic-input", action="store_true", help="SPP models: export for any input size"
    )
    p.add_argument("--batch-size", type=int, default=o.batch_size)
    p.add_argument("--lr", type=float, default=o.lr)
    p.add_argument("--weight-decay", type=float, default=o.weight_decay)
    p.add_argument("--beta", type=float, default=o.beta, help="weight of the rotation term")
    p.add_argument("--seed", type=int, default=o.seed)
    p.add_argument("--sources", default=o.sources, help="synthetic mix family:rig:weight,...")
    p.add_argument(
        "--render-size",
        default=f"{o.render_width}x{o.render_height}",
        help="WxH the scenes are rendered at",
    )
    p.add_argument("--textureless-share", type=float, default=o.textureless_share)
    p.add_argument(
        "--supersample",
        type=int,
        default=o.supersample,
        help="rays per pixel per axis of the renderer",
    )
    p.add_argument(
        "--photo-effects",
        action="store_true",
        help="vignetting, blur and JPEG on the synthetic training views (not on validation)",
    )
    p.add_argument(
        "--specular",
        action="store_true",
        help="specular highlights on the synthetic training views (not on validation)",
    )
    p.add_argument(
        "--no-augment", action="store_true", help="squash only, no random shorter-side crops"
    )
    p.add_argument(
        "--val-pairs", type=int, default=o.val_pairs_per_source, help="validation pairs per source"
    )
    p.add_argument(
        "--freeze-blocks",
        type=int,
        default=o.freeze_blocks,
        help="frozen leading blocks of the branch",
    )
    p.add_argument(
        "--train-bn", action="store_true", help="update batch-norm statistics (default: frozen)"
    )
    p.add_argument(
        "--cache-blocks",
        type=int,
        default=o.cache_blocks,
        help="freeze and cache the first N branch stages (0: off)",
    )
    p.add_argument(
        "--pool-pairs",
        type=int,
        default=o.pool_pairs,
        help="cached pairs kept (with --cache-blocks)",
    )
    p.add_argument(
        "--reuse",
        type=int,
        default=o.reuse,
        help="steps per newly rendered batch (with --cache-blocks)",
    )
    p.add_argument(
        "--real",
        action="append",
        default=None,
        help="real scene folder(s) to train on too (repeatable, or comma-separated)",
    )
    p.add_argument(
        "--holdout-scene",
        action="append",
        default=None,
        metavar="NAME",
        help="leave this --real scene out whole (folder name or path; repeatable): evaluate on it",
    )
    p.add_argument(
        "--init-model",
        default="",
        metavar="DIR",
        help="start from the trained weights of an exported model folder (encoder.onnx + head.onnx)",
    )
    p.add_argument(
        "--real-share",
        type=float,
        default=o.real_share,
        help="share of batch chunks drawn from --real",
    )
    p.add_argument("--real-min-overlap", type=float, default=o.real_min_overlap)
    p.add_argument(
        "--real-holdout-every",
        type=int,
        default=o.real_holdout_every,
        help="hold out every K-th view of the --real scenes (pairs touching one are not trained on; evaluate with --heldout-every K)",
    )
    p.add_argument(
        "--trunk-runtime",
        default=o.trunk_runtime,
        help="what runs the cached trunk: onnxruntime or torch",
    )
    p.add_argument("--steps", type=int, default=None, help="stop after this many steps in total")
    p.add_argument(
        "--minutes", type=float, default=None, help="stop after this many minutes in this session"
    )
    p.add_argument("--checkpoint-minutes", type=float, default=5.0)
    p.add_argument("--val-minutes", type=float, default=10.0)
    p.add_argument(
        "--val-steps",
        type=int,
        default=None,
        help="validate every N steps instead of every --val-minutes",
    )
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


RESUME_OVERRIDES = (
    "lr",
    "weight_decay",
    "beta",
    "batch_size",
    "reuse",
    "real",
    "real_share",
    "pool_pairs",
    "real_holdout_every",
    "real_min_overlap",
    "holdout_scenes",
)
"""Training options a resumed run takes from the command line instead of its saved options."""


def explicit_overrides(args: argparse.Namespace, argv: list[str]) -> dict[str, Any]:
    """The :data:`RESUME_OVERRIDES` options written out in ``argv`` (``--lr 1e-4`` counts even
    when 1e-4 is the default: a resumed run may have been started with another value)."""
    given = {tok[2:].split("=", 1)[0].replace("-", "_") for tok in argv if tok.startswith("--")}
    if "holdout_scene" in given:
        given.add("holdout_scenes")
    lists = {"real": args.real, "holdout_scenes": args.holdout_scene}
    return {
        name: ",".join(lists[name] or []) if name in lists else getattr(args, name)
        for name in RESUME_OVERRIDES
        if name in given
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m relpose.train``."""
    a = parse_args(argv)
    rw, rh = (int(v) for v in a.render_size.lower().split("x"))
    config = ModelConfig(
        branch=a.branch,
        head=a.head,
        plan=a.plan,
        input_width=a.width,
        input_height=a.height,
        reduce=a.reduce,
        hidden=a.hidden,
        pretrained=not a.no_pretrained,
        dynamic_input=a.dynamic_input,
    )
    options = TrainOptions(
        batch_size=a.batch_size,
        lr=a.lr,
        weight_decay=a.weight_decay,
        beta=a.beta,
        seed=a.seed,
        sources=a.sources,
        render_width=rw,
        render_height=rh,
        textureless_share=a.textureless_share,
        supersample=a.supersample,
        photo_effects=a.photo_effects,
        specular=a.specular,
        augment=not a.no_augment,
        val_pairs_per_source=a.val_pairs,
        freeze_blocks=a.freeze_blocks,
        freeze_bn=not a.train_bn,
        cache_blocks=a.cache_blocks,
        pool_pairs=a.pool_pairs,
        reuse=a.reuse,
        trunk_runtime=a.trunk_runtime,
        real=",".join(a.real or []),
        real_share=a.real_share,
        real_min_overlap=a.real_min_overlap,
        real_holdout_every=a.real_holdout_every,
        holdout_scenes=",".join(a.holdout_scene or []),
        init_model=a.init_model,
    )
    overrides = explicit_overrides(a, sys.argv[1:] if argv is None else argv)
    try:
        record = _train_main(a, config, options, overrides)
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(record))
    return 0


def _train_main(
    a: argparse.Namespace, config: ModelConfig, options: TrainOptions, overrides: dict[str, Any]
) -> dict[str, Any]:
    return train(
        a.run,
        config,
        options,
        max_steps=a.steps,
        max_minutes=a.minutes,
        checkpoint_minutes=a.checkpoint_minutes,
        val_minutes=a.val_minutes,
        val_steps=a.val_steps,
        threads=a.threads,
        init=a.init,
        progress=not a.no_progress,
        overrides=overrides,
    )
