#!/usr/bin/env bash
# Scores one set of weights everywhere the model card reads: the three eval protocols and the
# real detections (the balancing trial, and each participant of the two-participant trial),
# then prints one summary line each.
# Usage: scripts/eval_weights.sh WEIGHTS.safetensors OUT_DIR [DATA_DIR]   (DATA_DIR: ../shared/data)
set -euo pipefail
cd "$(dirname "$0")/.."
W=${1:?usage: scripts/eval_weights.sh WEIGHTS.safetensors OUT_DIR [DATA_DIR]}
O=${2:?usage: scripts/eval_weights.sh WEIGHTS.safetensors OUT_DIR [DATA_DIR]}
DATA=${3:-../shared/data}
BIN=${POTR3D_BIN:-${CARGO_TARGET_DIR:-target}/release/potr3d}
PY=${POTR3D_PYTHON:-.venv/bin/python}
mkdir -p "$O"
"$BIN" export --weights "$W" --out "$O/model.onnx" > "$O/export.log"
POTR3D_BIN=$BIN scripts/eval_protocols.sh "$O/model.onnx" "$O/" "$DATA"
"$PY" scripts/multiview_check.py "$BIN" "$O/model.onnx" --out "$O/real-balancing" > "$O/real-balancing.log" 2>&1
for k in 0 1; do
  "$PY" scripts/multiview_check.py "$BIN" "$O/model.onnx" --data tests/data/pose2sim-participants --participant $k \
    --out "$O/real-participant$k" > "$O/real-participant$k.log" 2>&1
done
"$PY" - "$O" <<'P'
import json, sys
o = sys.argv[1]
keys = ["mpjpe_abs_mm", "mpjpe_rel_mm", "pa_mpjpe_mm", "mpjve_rel_mm", "mpjve_abs_mm", "pck_abs", "pck_rel",
        "shoulder_ratio", "hip_ratio", "root_depth_bias_pct"]
for p in ["val", "unseen-views", "holdout"]:
    m = json.load(open(f"{o}/{p}.json"))["all"]
    print(f"{p}: " + ", ".join(f"{k} {m[k]:.{3 if 'ratio' in k else 2}f}" for k in keys))
for t in ["real-balancing", "real-participant0", "real-participant1"]:
    variants = json.load(open(f"{o}/{t}/multiview_check.json"))["variants"]
    v, rig = variants["ids"]["pooled"], variants["rig2d"]["pooled"]["model"]["pa_mpjpe_mm"]
    own = variants["ids_own"]["pooled"]["model"]["pa_mpjpe_mm"]
    one = variants["ids_one"]["pooled"]["model"]["pa_mpjpe_mm"]
    mo, fl = v["model"], v["flat"]
    print(f"{t} (participant ids, 4 cameras): PA-MPJPE {mo['pa_mpjpe_mm']['mean']:.1f} / {mo['pa_mpjpe_mm']['median']:.1f}, "
          f"MPJPE rel {mo['mpjpe_rel_mm']['mean']:.1f}, shoulder {mo['shoulder_ratio']['median']:.2f}, hip {mo['hip_ratio']['median']:.2f}, "
          f"depth {mo['depth_err_pct']['mean']:+.1f} %; flat PA-MPJPE {fl['pa_mpjpe_mm']['mean']:.1f} / {fl['pa_mpjpe_mm']['median']:.1f}; "
          f"the fit's one pass {one['mean']:.1f} / {one['median']:.1f}; without the bone fit {own['mean']:.1f} / {own['median']:.1f}; "
          f"pose alone (the reference redrawn on the lifter's skeleton, exact 2D) {rig['mean']:.1f} / {rig['median']:.1f}")
P
