#!/usr/bin/env bash
# The ablation studies of docs/ablations.md. Every variant of a study trains with the same
# budget (the step count in its config), then its best checkpoint is evaluated on the val
# protocol (held-out motions, training cameras), the unseen-views protocol and the two-person
# holdout.
#   STUDY=ablations-ft  (default) fine-tunes of the shipped h10 (runs/h10-limb-mix/best.safetensors),
#                       one change each; the weights without IPST or SJTT are made by
#                       scripts/drop_block.py, the grown ones (deeper-l4, wider-mlp4) by
#                       scripts/grow_model.py.
#   STUDY=ablations     from scratch, D 32, L 2: the first study, of the collapsed models (its
#                       configs predate person_norm's default, so a rerun trains another model).
# Configs: experiments/$STUDY/<variant>.train.json; runs: runs/$STUDY/<variant>/; eval tables:
# experiments/$STUDY/results/<variant>.<protocol>.{md,json}.
# Usage: [STUDY=...] scripts/ablations.sh [VARIANT ...]   (every variant of the study when none)
# Needs ../shared/data (or DATA=...). A run that already finished is resumed, i.e. skipped.
# POTR3D_BIN=... uses that binary instead of building (a copy, so that a rebuild while the
# study runs does not change the binary between variants).
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-../shared/data}
STUDY=${STUDY:-ablations-ft}
if [ -z "${POTR3D_BIN:-}" ]; then
  cargo build --release --locked --quiet
  POTR3D_BIN=${CARGO_TARGET_DIR:-target}/release/potr3d
fi
BIN=$POTR3D_BIN
mkdir -p "experiments/$STUDY/results" "runs/$STUDY"
variants=("$@")
if [ ${#variants[@]} -eq 0 ]; then
  for c in "experiments/$STUDY"/*.train.json; do
    variants+=("$(basename "$c" .train.json)")
  done
fi
if [ "$STUDY" = ablations-ft ]; then
  for block in ipst sjtt; do
    w=runs/ablations-ft/h10-no-$block.safetensors
    [ -f "$w" ] || python3 scripts/drop_block.py runs/h10-limb-mix/best.safetensors "$block" "$w"
  done
  # The capacity rows: h10 grown in place (scripts/grow_model.py), the same function at step 0.
  w=runs/ablations-ft/h10-l4.safetensors
  [ -f "$w" ] || python3 scripts/grow_model.py runs/h10-limb-mix/best.safetensors "$w" --layers 4 --seed 1
  w=runs/ablations-ft/h10-mlp4.safetensors
  [ -f "$w" ] || python3 scripts/grow_model.py runs/h10-limb-mix/best.safetensors "$w" --mlp-ratio 4 --seed 1
fi
for v in "${variants[@]}"; do
  run=runs/$STUDY/$v
  resume=()
  [ -f "$run/last.ckpt.safetensors" ] && resume=(--resume)
  "$BIN" train --config "experiments/$STUDY/$v.train.json" --data "$DATA/train" --out "$run" "${resume[@]}"
  res=experiments/$STUDY/results/$v
  POTR3D_BIN=$BIN scripts/eval_protocols.sh "$run/best.safetensors" "$res." "$DATA"
done
