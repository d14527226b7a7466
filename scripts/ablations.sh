#!/usr/bin/env bash
# The ablation study of docs/ablations.md: every variant in experiments/ablations/ trains with
# the same budget (the step count in its config), then its best checkpoint is evaluated on the
# unseen-views protocol and the two-person holdout. Runs go to runs/ablations/<variant>/, eval
# tables to experiments/ablations/results/<variant>.<protocol>.{md,json}.
# Usage: scripts/ablations.sh [VARIANT ...]   (all variants when none is given)
# Needs ../shared/data (or DATA=...). A run that already finished is resumed, i.e. skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-../shared/data}
cargo build --release --locked --quiet
BIN=${CARGO_TARGET_DIR:-target}/release/potr3d
mkdir -p experiments/ablations/results runs/ablations
variants=("$@")
if [ ${#variants[@]} -eq 0 ]; then
  variants=(full no-ipst no-sjtt aug-pt aug-pt-pr aug-pt-pr-gpt)
fi
for v in "${variants[@]}"; do
  run=runs/ablations/$v
  resume=()
  [ -f "$run/last.ckpt.safetensors" ] && resume=(--resume)
  "$BIN" train --config "experiments/ablations/$v.train.json" --data "$DATA/train" --out "$run" "${resume[@]}"
  res=experiments/ablations/results/$v
  "$BIN" eval --model "$run/best.safetensors" --data "$DATA/train" --protocol unseen-views --out "$res.unseen-views.json" > "$res.unseen-views.md"
  "$BIN" eval --model "$run/best.safetensors" --data "$DATA/holdout/cmu-pairs" --protocol holdout --out "$res.holdout.json" > "$res.holdout.md"
done
