#!/usr/bin/env bash
# One fine-tuning run of an exported xfeat16-flow model with issue 13's first split (DTU scan
# 24 and fountain-P11 held out whole; the dino hemisphere and castle-P30 real, half of each
# batch; the synthetic mix otherwise), lr 1e-4; the arguments after RUN_DIR are passed to
# `python -m relpose.train` (the size, --minutes or --steps, --seed, --specular, ...).
# Used by scripts/resolution_holdout.sh and scripts/specular_holdout.sh. Resumable.
#   scripts/tune_holdout.sh INIT_MODEL_DIR RUN_DIR [TRAIN OPTIONS...]
set -euo pipefail
cd "$(dirname "$0")/.."
INIT=${1:?usage: scripts/tune_holdout.sh INIT_MODEL_DIR RUN_DIR [TRAIN OPTIONS...]}
RUN=${2:?usage: scripts/tune_holdout.sh INIT_MODEL_DIR RUN_DIR [TRAIN OPTIONS...]}
shift 2
S=${RELPOSE_SHARED_DATA:-../shared/data}
.venv/bin/python -m relpose.train --run "$RUN" --branch xfeat16 --head flow --init-model "$INIT" \
  --cache-blocks 1 --lr 1e-4 --reuse 8 --pool-pairs 6000 --batch-size 32 --real-share 0.5 \
  --real-min-overlap 0.3 --val-pairs 24 --val-minutes 10 --checkpoint-minutes 3 --threads 2 \
  --no-progress --real "$S/dtu_scan24_384" --real "$S/middlebury_dino" \
  --real "$S/strecha/fountain-P11" --real "$S/strecha/castle-P30" \
  --holdout-scene dtu_scan24_384 --holdout-scene fountain-P11 "$@"
