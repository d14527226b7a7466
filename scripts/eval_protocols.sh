#!/usr/bin/env bash
# The three eval protocols of the model card (val, unseen-views, holdout) for one model, the one
# place that runs them for ship_model.sh, eval_weights.sh and ablations.sh. Writes
# PREFIX<protocol>.md and PREFIX<protocol>.json (PREFIX "models/eval/" gives models/eval/val.md).
# Usage: scripts/eval_protocols.sh MODEL(.onnx|.safetensors) PREFIX [DATA_DIR]   (DATA_DIR: ../shared/data)
# POTR3D_BIN=... picks the binary (default: the release build in CARGO_TARGET_DIR or target/).
set -euo pipefail
cd "$(dirname "$0")/.."
M=${1:?usage: scripts/eval_protocols.sh MODEL PREFIX [DATA_DIR]}
P=${2:?usage: scripts/eval_protocols.sh MODEL PREFIX [DATA_DIR]}
DATA=${3:-../shared/data}
BIN=${POTR3D_BIN:-${CARGO_TARGET_DIR:-target}/release/potr3d}
for p in val unseen-views holdout; do
  d=$DATA/train
  [ $p = holdout ] && d=$DATA/holdout/cmu-pairs
  "$BIN" eval --model "$M" --data "$d" --protocol $p --threads 1 --out "$P$p.json" > "$P$p.md"
done
