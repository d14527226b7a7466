#!/usr/bin/env bash
# The main job on the shipped default: builds potr3d, exports the shipped default config
# (models/default.config.json) to ONNX and lifts the bundled sample with tract.
# No trained weights are shipped yet (see models/README.md): the export uses seeded random
# weights, so the numbers show the pipeline, not a pose estimate.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out}
mkdir -p "$OUT"
cargo build --release --locked
BIN=${CARGO_TARGET_DIR:-target}/release/potr3d
"$BIN" export --config models/default.config.json --init random --seed 1 --out "$OUT/potr3d-default.onnx"
"$BIN" describe "$OUT/potr3d-default.onnx" > "$OUT/potr3d-default.describe.json"
"$BIN" lift examples/walkers.tracks2d.json --model "$OUT/potr3d-default.onnx" --out "$OUT/walkers.poses3d.json"
