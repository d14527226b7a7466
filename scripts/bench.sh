#!/usr/bin/env bash
# The runtimes benchmark (docs/performance.md): candle, tract and onnxruntime side by side on the
# same model and inputs, the matmul peak, scaling over N and T, and lift memory.
# Usage: scripts/bench.sh [--model models/potr3d.onnx] [--runs 20] [--quick] [--clip-only] [--profile]
# (rows "tract, ..., 9 blocks fused": potr3d_runtime::fused; POTR3D_TRACT_FUSION=0 turns it off in the runtime)
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-python.sh >/dev/null
PY="$PWD/.venv/bin/python"
ORT_DYLIB_PATH=$("$PY" -c 'import glob, os, onnxruntime; print(sorted(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so.1.*")))[0])')
export ORT_DYLIB_PATH
echo "onnxruntime library: $ORT_DYLIB_PATH"
cargo build --release --locked --quiet
cargo bench --locked --bench runtimes -- "$@"
