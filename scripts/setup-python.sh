#!/usr/bin/env bash
# Creates .venv with the reference tools the equivalence suite uses: the PyPI onnxruntime
# wheel (its shared library is loaded by the `ort` crate at run time) and the `onnx` checker.
# Idempotent: a venv that already has the pinned versions is reused.
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_VERSION=1.31.1
ONNX_VERSION=1.23.2
VENV=.venv
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
have() { "$VENV/bin/python" -c "import importlib.metadata as m,sys; sys.exit(m.version('$1')!='$2')" 2>/dev/null; }
if ! have onnxruntime "$ORT_VERSION" || ! have onnx "$ONNX_VERSION"; then
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    "onnxruntime==$ORT_VERSION" "onnx==$ONNX_VERSION" numpy
fi
