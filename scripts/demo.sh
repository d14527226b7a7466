#!/usr/bin/env bash
# The main job on the shipped default: builds potr3d and lifts the bundled sample
# (examples/demo.tracks2d.json: three people of CMU subject 131 composed by the data engine)
# with the shipped model models/potr3d.onnx, writing out/demo.poses3d.json and out/demo.gif.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked
BIN=${CARGO_TARGET_DIR:-target}/release/potr3d
"$BIN" describe models/potr3d.onnx > /dev/null
"$BIN" demo --model models/potr3d.onnx --out "${1:-out}"
