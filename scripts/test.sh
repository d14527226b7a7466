#!/usr/bin/env bash
# The test command (README, .ci/run): sets up what it needs, builds everything and runs every
# test, the equivalence suite against onnxruntime and the onnx checker included.
set -euo pipefail
cd "$(dirname "$0")/.."
# Style first: rustfmt.toml is the style, and clippy's warnings are errors (the project's lint
# choices are in Cargo.toml's [workspace.lints]).
cargo fmt --all --check
cargo clippy --release --locked --workspace --all-targets -- -D warnings
./scripts/setup-python.sh
# A real browser for the HTML viewer test (tests/viewer.rs).
./scripts/setup-browser.sh
export POTR3D_PYTHON="$PWD/.venv/bin/python"
# The wheel's versioned library file (the unversioned name does not exist in the wheel).
ORT_DYLIB_PATH=$("$POTR3D_PYTHON" -c 'import glob, os, onnxruntime; print(sorted(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), "capi", "libonnxruntime.so.1.*")))[0])')
export ORT_DYLIB_PATH
echo "onnxruntime library: $ORT_DYLIB_PATH"
# --nocapture so the equivalence table and the checker's report are printed.
cargo test --release --workspace --locked -- --nocapture --test-threads=2
