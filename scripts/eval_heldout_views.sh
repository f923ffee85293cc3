#!/usr/bin/env bash
# A model on the views every real scene's training held out (every second one:
# --real-holdout-every 2) and on held-out synthetic pairs of four motion families, beside the
# image-blind prior (models/MODEL_CARD.md, stage 3).
#   scripts/eval_heldout_views.sh MODEL_DIR OUT_DIR [CLASSICAL]   (CLASSICAL e.g. orb+5pt,sift+5pt)
set -euo pipefail
cd "$(dirname "$0")/.."
S=${RELPOSE_SHARED_DATA:-../shared/data}
.venv/bin/python -m relpose.train.evaluate --model "$1" --synth-pairs 30 \
  --sources object:dtu49,free:random,forward:random,handheld:random --seed 0 \
  --heldout-scene "$S/dtu_scan24_384@0.5" --heldout-scene "$S/middlebury_dino@0.7" \
  --heldout-scene "$S/strecha/fountain-P11@0.3" --heldout-scene "$S/strecha/castle-P30@0.3" \
  --heldout-every 2 --classical "${3:-}" --out "$2"
