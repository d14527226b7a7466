#!/usr/bin/env python3
"""Writes the one-op ONNX files of the softmax experiment in docs/performance.md: ONNX Softmax
over the last axis, the same as ReduceMax/Sub/Exp/ReduceSum/Div, and Softmax over a last axis
padded to a multiple of 4, at the score shapes of the shipped model's three attentions
(B=1, T=27, N=3, 8 heads). Time them with
  ./scripts/bench.sh $(for f in OUT/*.onnx; do echo --time-file $f; done)
Usage: .venv/bin/python scripts/softmax_forms.py OUT_DIR"""
import os
import sys

import onnx
from onnx import TensorProto, helper

SHAPES = {"ipst": [1, 27, 8, 45, 45], "spst": [27, 3, 8, 15, 15], "sjtt": [3, 15, 8, 27, 27],
          "ipst48": [1, 27, 8, 45, 48], "spst16": [27, 3, 8, 15, 16], "sjtt28": [3, 15, 8, 27, 28]}


def save(nodes, shape, path, inits=()):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, shape)
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, shape)
    g = helper.make_graph(nodes, "g", [x], [y], initializer=list(inits))
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], ir_version=8), path)


def main(out):
    os.makedirs(out, exist_ok=True)
    for name, shape in SHAPES.items():
        save([helper.make_node("Softmax", ["x"], ["y"], axis=-1)], shape, f"{out}/{name}.softmax.onnx")
        if name.isalpha():
            axes = helper.make_tensor("ax", TensorProto.INT64, [1], [-1])
            nodes = [helper.make_node("ReduceMax", ["x"], ["m"], axes=[-1], keepdims=1),
                     helper.make_node("Sub", ["x", "m"], ["d"]),
                     helper.make_node("Exp", ["d"], ["e"]),
                     helper.make_node("ReduceSum", ["e", "ax"], ["s"], keepdims=1),
                     helper.make_node("Div", ["e", "s"], ["y"])]
            save(nodes, shape, f"{out}/{name}.decomposed.onnx", [axes])


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/softmax-forms")
