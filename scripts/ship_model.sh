#!/usr/bin/env bash
# Ships a training run's best weights as the default model: models/potr3d.safetensors, its
# config, the exported models/potr3d.onnx, and the eval tables of the three protocols
# (models/eval/*.md and *.json), which the model card quotes.
# Usage: scripts/ship_model.sh RUN_DIR [DATA_DIR]   (DATA_DIR defaults to ../shared/data)
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=${1:?usage: scripts/ship_model.sh RUN_DIR [DATA_DIR]}
DATA=${2:-../shared/data}
BIN=${CARGO_TARGET_DIR:-target}/release/potr3d
mkdir -p models/eval
cp "$RUN/best.safetensors" models/potr3d.safetensors
cp "$RUN/loss.png" models/potr3d.loss.png
"$BIN" export --weights models/potr3d.safetensors --out models/potr3d.onnx
python3 -c 'import json,sys; print(json.dumps(json.load(open(sys.argv[1]))["model"], indent=2))' "$RUN/train.json" > models/potr3d.config.json
POTR3D_BIN=$BIN scripts/eval_protocols.sh models/potr3d.onnx models/eval/ "$DATA"
cat models/eval/val.md models/eval/unseen-views.md models/eval/holdout.md
