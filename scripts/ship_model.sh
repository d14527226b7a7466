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
"$BIN" eval --model models/potr3d.onnx --data "$DATA/train" --protocol val --out models/eval/val.json | tee models/eval/val.md
"$BIN" eval --model models/potr3d.onnx --data "$DATA/train" --protocol unseen-views --out models/eval/unseen-views.json | tee models/eval/unseen-views.md
"$BIN" eval --model models/potr3d.onnx --data "$DATA/holdout/cmu-pairs" --protocol holdout --out models/eval/holdout.json | tee models/eval/holdout.md
