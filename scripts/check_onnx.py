"""Validates exported potr3d models with the reference `onnx` package.

Usage: check_onnx.py MODEL.onnx [MODEL.onnx ...]
Runs onnx.checker.check_model(full_check=True) and strict shape inference, then checks that
the inferred output shapes are [B, T, N, K, 3] with the symbolic dims carried through.
Exits non-zero, naming the file and the problem, on the first failure.
"""
import sys

import onnx
from onnx import shape_inference


def dims(value_info):
    return [d.dim_param or d.dim_value for d in value_info.type.tensor_type.shape.dim]


def check(path):
    model = onnx.load(path)
    onnx.checker.check_model(model, full_check=True)
    inferred = shape_inference.infer_shapes(model, check_type=True, strict_mode=True, data_prop=True)
    k = dims(model.graph.input[0])[3]
    for out in inferred.graph.output:
        got = dims(out)
        if got != ["B", "T", "N", k, 3]:
            raise ValueError(f"output {out.name} has inferred shape {got}, expected [B, T, N, {k}, 3]")
    props = {p.key: p.value for p in model.metadata_props}
    for key in ("potr3d.format_version", "potr3d.config", "potr3d.joints", "potr3d.parents"):
        if key not in props:
            raise ValueError(f"metadata key {key} missing")
    print(f"ok {path}: opset {model.opset_import[0].version}, {len(model.graph.node)} nodes")


if __name__ == "__main__":
    failed = False
    for p in sys.argv[1:]:
        try:
            check(p)
        except Exception as e:  # report every file, then fail
            print(f"FAIL {p}: {type(e).__name__}: {e}")
            failed = True
    sys.exit(1 if failed else 0)
