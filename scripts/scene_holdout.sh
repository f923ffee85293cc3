#!/usr/bin/env bash
# Issue 13's scene-level holdout run (models/MODEL_CARD.md, "Scenes held out whole"): the
# synthetic-only model of commit 9ed4f29 fine-tuned on the real scenes it does NOT hold out
# (the Middlebury dino hemisphere and Strecha castle-P30; DTU scan 24 and Strecha fountain-P11
# held out whole) plus the synthetic mix with forward and hand-held motion, then evaluated on
# the held-out scenes beside the synthetic-only and the shipped model. Resumable (last.pt).
#   scripts/scene_holdout.sh [RUN_DIR] [MINUTES]      (needs make setup-dev and ../shared/data)
# Which scenes are held out: HOLDOUT (scene names, default the first run's) and EVAL (the
# evaluation folders, DIR@MIN_OVERLAP). The second run (dino and castle held out):
#   HOLDOUT="middlebury_dino castle-P30" \
#   EVAL="$S/middlebury_dino@0.7 $S/strecha/castle-P30@0.3" scripts/scene_holdout.sh runs/holdout2 50
# BRANCH=xfeat16 trains the XFeat-encoder model from scratch instead (no synthetic-only stage:
# its frozen encoder is XFeat's, only the head learns; HEAD=flow for the flow head) and
# evaluates it alone:
#   BRANCH=xfeat16 scripts/scene_holdout.sh runs/holdout-xfeat 60
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:-runs/scene-holdout}
MINUTES=${2:-22}
S=${RELPOSE_SHARED_DATA:-../shared/data}
HOLDOUT=${HOLDOUT:-dtu_scan24_384 fountain-P11}
EVAL=${EVAL:-$S/dtu_scan24_384@0.5 $S/strecha/fountain-P11@0.3}
HOLD_ARGS=()
for h in $HOLDOUT; do HOLD_ARGS+=(--holdout-scene "$h"); done
SETS=()
for e in $EVAL; do SETS+=(--scene "$e"); done
BRANCH=${BRANCH:-effnet16}
PY=.venv/bin/python
if [ "$BRANCH" = xfeat16 ]; then
  ARCH_ARGS=(--branch xfeat16 --cache-blocks 1 --lr 3e-4 --reuse 8 --pool-pairs 6000)
else
  mkdir -p "$RUN/synth0"
  for f in encoder.onnx head.onnx; do git show "9ed4f29:models/default/$f" > "$RUN/synth0/$f"; done
  ARCH_ARGS=(--branch effnet16 --cache-blocks 11 --init-model "$RUN/synth0" --lr 1e-4 --reuse 4
    --pool-pairs 3000)
fi
$PY -m relpose.train --run "$RUN/train" --head "${HEAD:-corr}" "${ARCH_ARGS[@]}" \
  --batch-size 32 --render-size 304x228 --real-share 0.5 --real-min-overlap 0.3 --val-pairs 24 --val-minutes 7 \
  --checkpoint-minutes 3 --threads 2 --no-progress \
  --real "$S/dtu_scan24_384" --real "$S/middlebury_dino" --real "$S/strecha/fountain-P11" \
  --real "$S/strecha/castle-P30" "${HOLD_ARGS[@]}" --minutes "$MINUTES"
$PY -m relpose.train.export --checkpoint "$RUN/train/last.pt" --out "$RUN/model"
SRC="--sources object:dtu49,free:random,forward:random,handheld:random"
$PY -m relpose.train.evaluate --model "$RUN/model" --synth-pairs 30 $SRC "${SETS[@]}" --seed 0 \
  --classical orb+5pt,sift+5pt --out "$RUN/eval-model"
[ "$BRANCH" = xfeat16 ] && exit 0
for m in synth0:"$RUN/synth0" default:models/default; do
  $PY -m relpose.train.evaluate --model "${m#*:}" --synth-pairs 30 $SRC "${SETS[@]}" --seed 0 \
    --classical '' --out "$RUN/eval-${m%%:*}"
done
