#!/usr/bin/env python3
"""The model weights of a training checkpoint, as a `Lifter::load` file.

    python3 scripts/checkpoint_weights.py runs/RUN/last.ckpt.safetensors OUT.safetensors

A run's `last.ckpt.safetensors` holds `param.*` (the weights), `adam.*` (the optimizer's state)
and the training config; `best.safetensors` holds only the best weights. This writes the
checkpoint's own weights (its step in the metadata) with the model config, so a run can be
scored at an exact step (e.g. two runs at equal steps) by `potr3d export` and `potr3d eval`.
Standard library only.
"""
import json, os, struct, sys


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    src, dst = sys.argv[1], sys.argv[2]
    with open(src, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        head, data = json.loads(f.read(n)), f.read()
    meta = head.pop("__metadata__", {})
    if "train_config" not in meta or not any(k.startswith("param.") for k in head):
        sys.exit(f"error: {src}: not a potr3d training checkpoint (no train_config or param.* tensors)")
    out, blobs, off = {}, [], 0
    for k in sorted(k for k in head if k.startswith("param.")):
        v = head[k]
        b = data[v["data_offsets"][0]:v["data_offsets"][1]]
        out[k[len("param."):]] = {"dtype": v["dtype"], "shape": v["shape"], "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    model = json.loads(meta["train_config"])["model"]
    out["__metadata__"] = {"potr3d.weights_format": "1", "potr3d.config": json.dumps(model, separators=(",", ":")), "step": meta.get("step", "")}
    hdr = json.dumps(out, separators=(",", ":")).encode()
    hdr += b" " * (-len(hdr) % 8)
    tmp = dst + ".tmp"
    with open(tmp, "wb") as g:
        g.write(struct.pack("<Q", len(hdr)))
        g.write(hdr)
        for b in blobs:
            g.write(b)
    os.replace(tmp, dst)   # atomic: a half-written file never takes the name
    print(f"wrote {dst} (step {meta.get('step')}, {len(blobs)} tensors)")


if __name__ == "__main__":
    main()
