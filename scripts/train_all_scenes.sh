#!/usr/bin/env bash
# The shipped model's stage 3 (models/MODEL_CARD.md): the stage-2 model (the DTU scan 24
# fine-tune, commit 075c133's models/default) fine-tuned on every real scene the readers load
# (DTU scan 24, the Middlebury dino hemisphere, Strecha fountain-P11 and castle-P30), every
# second view of each held out (--real-holdout-every 2), half of each batch real, plus the
# synthetic mix with forward and hand-held motion. Resumable (last.pt); then exported.
#   scripts/train_all_scenes.sh [RUN_DIR] [MINUTES] [EXTRA TRAIN FLAGS...]
# (needs make setup-dev and ../shared/data, or RELPOSE_SHARED_DATA). Run 2 of 15 Dec 2026
# added --photo-effects.
# BRANCH=xfeat16 INIT=DIR fine-tunes an exported xfeat16 model (e.g. the scene-held-out run of
# scripts/scene_holdout.sh) instead of stage 2:
#   BRANCH=xfeat16 INIT=runs/holdout-xfeat/model scripts/train_all_scenes.sh runs/all-xfeat 30
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:-runs/all-scenes}
MINUTES=${2:-70}
shift $(( $# < 2 ? $# : 2 ))
S=${RELPOSE_SHARED_DATA:-../shared/data}
PY=.venv/bin/python
BRANCH=${BRANCH:-effnet16}
if [ "$BRANCH" = xfeat16 ]; then
  ARCH_ARGS=(--branch xfeat16 --cache-blocks 1 --init-model "${INIT:?BRANCH=xfeat16 needs INIT}")
else
  mkdir -p "$RUN/stage2"
  for f in encoder.onnx head.onnx; do git show "075c133:models/default/$f" > "$RUN/stage2/$f"; done
  ARCH_ARGS=(--branch effnet16 --cache-blocks 11 --init-model "$RUN/stage2")
fi
$PY -m relpose.train --run "$RUN/train" --head "${HEAD:-corr}" "${ARCH_ARGS[@]}" \
  --batch-size 32 --render-size 304x228 --lr 1e-4 --reuse 4 \
  --pool-pairs 3000 --real-share 0.5 --real-min-overlap 0.3 --real-holdout-every 2 \
  --val-pairs 24 --val-minutes 10 --checkpoint-minutes 3 --threads 2 --no-progress \
  --real "$S/dtu_scan24_384" --real "$S/middlebury_dino" --real "$S/strecha/fountain-P11" \
  --real "$S/strecha/castle-P30" --minutes "$MINUTES" "$@"
$PY -m relpose.train.export --checkpoint "$RUN/train/last.pt" --out "$RUN/model"
