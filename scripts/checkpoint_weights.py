#!/usr/bin/env python3
"""The model weights of a training checkpoint, as a `Lifter::load` file.

    python3 scripts/checkpoint_weights.py runs/RUN/last.ckpt.safetensors OUT.safetensors

A run's `last.ckpt.safetensors` holds `param.*` (the weights), `adam.*` (the optimizer's state)
and the training config; `best.safetensors` holds only the best weights. This writes the
checkpoint's own weights (its step in the metadata) with the model config, so a run can be
scored at an exact step (e.g. two runs at equal steps) by `potr3d export` and `potr3d eval`.
Standard library only.
"""
import json, os, sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safetensors_file  # noqa: E402


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    src, dst = sys.argv[1], sys.argv[2]
    tensors, meta = safetensors_file.read(src)
    if "train_config" not in meta or not any(k.startswith("param.") for k in tensors):
        sys.exit(f"error: {src}: not a potr3d training checkpoint (no train_config or param.* tensors)")
    weights = {k[len("param."):]: v for k, v in tensors.items() if k.startswith("param.")}
    model = json.loads(meta["train_config"])["model"]
    out_meta = {"potr3d.weights_format": "1", "potr3d.config": json.dumps(model, separators=(",", ":")), "step": meta.get("step", "")}
    safetensors_file.write(dst, weights, out_meta)
    print(f"wrote {dst} (step {meta.get('step')}, {len(weights)} tensors)")

if __name__ == "__main__":
    main()
