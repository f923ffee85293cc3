#!/usr/bin/env bash
# Issue 13's resolution experiment (models/MODEL_CARD.md, "Input resolution"): a trained
# xfeat16-flow checkpoint (run 4 of scripts/scene_holdout.sh: DTU scan 24 and fountain-P11
# held out whole) fine-tuned at SIZE (default 448x336, the synthetic views rendered at that
# size) and, as the control, for the same number of steps at 227x227 (rendered at 304x228, as
# run 4); then every model exported at 227x227 and for any input size (`dynamic`: the core
# runs each image at its own size, XFeat capped at 1024 px a side), the tuned one also at
# SIZE, and evaluated on the held-out scenes. Resumable (each training run keeps its last.pt).
#   scripts/resolution_holdout.sh CHECKPOINT [RUN_DIR] [MINUTES] [SIZE]
#   e.g. scripts/resolution_holdout.sh runs/holdout-xflow/last-50min.pt runs/resolution 35
set -euo pipefail
cd "$(dirname "$0")/.."
CKPT=${1:?usage: scripts/resolution_holdout.sh CHECKPOINT [RUN_DIR] [MINUTES] [SIZE]}
RUN=${2:-runs/resolution}
MINUTES=${3:-35}
SIZE=${4:-448x336}
S=${RELPOSE_SHARED_DATA:-../shared/data}
PY=.venv/bin/python
W=${SIZE%x*}
H=${SIZE#*x}
mkdir -p "$RUN"
$PY -m relpose.train.export --checkpoint "$CKPT" --out "$RUN/init" > /dev/null
scripts/tune_holdout.sh "$RUN/init" "$RUN/train-$SIZE" --width "$W" --height "$H" \
  --render-size "$SIZE" --minutes "$MINUTES"
STEPS=$($PY -c "import sys; from relpose.train.train import load_checkpoint as l; print(l(sys.argv[1])['step'])" "$RUN/train-$SIZE/last.pt")
scripts/tune_holdout.sh "$RUN/init" "$RUN/train-227" --width 227 --height 227 \
  --render-size 304x228 --steps "$STEPS"
SETS=(--scene "$S/dtu_scan24_384@0.5" --scene "$S/strecha/fountain-P11@0.3")
SRC="--sources object:dtu49,free:random,forward:random,handheld:random"
for m in init:"$CKPT" "tuned-227:$RUN/train-227/last.pt" "tuned-$SIZE:$RUN/train-$SIZE/last.pt"; do
  name=${m%%:*}
  ck=${m#*:}
  sizes="227x227 dynamic"
  [ "$name" = "tuned-$SIZE" ] && sizes="$sizes $SIZE"  # also at the size it was tuned at
  for size in $sizes; do
    $PY -m relpose.train.export --checkpoint "$ck" --out "$RUN/$name@$size" --input-size "$size" > /dev/null
    synth=(--synth-pairs 0)
    [ "$size" = 227x227 ] && synth=(--synth-pairs 30 $SRC --seed 0)
    $PY -m relpose.train.evaluate --model "$RUN/$name@$size" "${synth[@]}" "${SETS[@]}" \
      --classical '' --out "$RUN/eval-$name@$size"
  done
done
