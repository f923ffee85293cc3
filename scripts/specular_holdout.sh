#!/usr/bin/env bash
# Issue 13's appearance check for specular highlights (models/MODEL_CARD.md, "Specular
# highlights"): a trained xfeat16-flow checkpoint (run 4 of scripts/scene_holdout.sh: DTU
# scan 24 and fountain-P11 held out whole) fine-tuned STEPS steps at 227x227 with and without
# `--specular` on the synthetic views, once per training seed of SEEDS (the seed of the
# synthetic stream and of the batches), each exported and evaluated on the held-out scenes and
# the synthetic test pairs (rendered without highlights). Resumable (a finished run is kept).
#   scripts/specular_holdout.sh CHECKPOINT [RUN_DIR] [STEPS] [SEEDS]
#   e.g. scripts/specular_holdout.sh runs/holdout-xflow/last-50min.pt runs/specular 1105 "0 1"
set -euo pipefail
cd "$(dirname "$0")/.."
CKPT=${1:?usage: scripts/specular_holdout.sh CHECKPOINT [RUN_DIR] [STEPS] [SEEDS]}
RUN=${2:-runs/specular}
STEPS=${3:-1105}
SEEDS=${4:-0 1}
S=${RELPOSE_SHARED_DATA:-../shared/data}
PY=.venv/bin/python
mkdir -p "$RUN"
$PY -m relpose.train.export --checkpoint "$CKPT" --out "$RUN/init" > /dev/null
SRC="--sources object:dtu49,free:random,forward:random,handheld:random"
for seed in $SEEDS; do
  for arm in plain specular; do
    extra=()
    [ "$arm" = specular ] && extra=(--specular)
    name="$arm-seed$seed"
    scripts/tune_holdout.sh "$RUN/init" "$RUN/train-$name" --width 227 --height 227 \
      --render-size 304x228 --steps "$STEPS" --seed "$seed" "${extra[@]}"
    $PY -m relpose.train.export --checkpoint "$RUN/train-$name/last.pt" --out "$RUN/$name" > /dev/null
    $PY -m relpose.train.evaluate --model "$RUN/$name" --synth-pairs 30 $SRC --seed 0 \
      --scene "$S/dtu_scan24_384@0.5" --scene "$S/strecha/fountain-P11@0.3" --classical '' \
      --out "$RUN/eval-$name"
  done
done
