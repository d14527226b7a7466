#!/usr/bin/env python3
"""A larger `Lifter::load` weights file that computes exactly what the smaller one does.

    python3 scripts/grow_model.py WEIGHTS.safetensors OUT.safetensors [--layers L] [--mlp-ratio R] [--seed S]

What for: the capacity rows of docs/collapse.md (tenth session). A model trained from scratch
takes about 2,000 steps to leave the mean pose on this machine, so capacity is measured as a
fine-tune of the trained model grown in place, against the fine-tune controls of the same
recipe (docs/ablations.md, study 2):

- `--layers L` appends layers after the last. Each block of a new layer is pre-norm
  (x + attn(LN(x)), then x + mlp(LN(x))), so with its attention output projection and its
  second MLP projection zero it is the identity. Its other weights are drawn N(0, 0.02), as
  `Lifter::random` draws them, so that the zero projections get a gradient.
- `--mlp-ratio R` widens every MLP's hidden layer. The new hidden units' input rows are drawn
  N(0, 0.02) (bias 0), their output columns are zero, so they add nothing until trained.

Every random number comes from `--seed` (default 1). Standard library only.
"""
import argparse, json, os, random, struct, sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safetensors_file  # noqa: E402

INIT_STD = 0.02  # model/src/lifter.rs INIT_STD
BLOCKS = ("spst", "ipst", "sjtt")


def f32(values):
    return struct.pack(f"<{len(values)}f", *values)


def unpack(t):
    dtype, shape, b = t
    if dtype != "F32":
        sys.exit(f"error: expected F32 tensors, found {dtype}")
    return list(struct.unpack(f"<{len(b) // 4}f", b)), shape


def tensor(shape, values):
    return ("F32", list(shape), f32(values))


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("weights")
    ap.add_argument("out")
    ap.add_argument("--layers", type=int)
    ap.add_argument("--mlp-ratio", type=float)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    randn = lambda n: [rng.gauss(0.0, INIT_STD) for _ in range(n)]
    tensors, meta = safetensors_file.read(a.weights)
    if "potr3d.config" not in meta:
        sys.exit(f"error: {a.weights}: not potr3d weights (no potr3d.config in the metadata)")
    cfg = json.loads(meta["potr3d.config"])
    d = cfg["dim"]
    blocks = [b for b in BLOCKS if b == "spst" or cfg.get(b, True)]

    hidden = int(round(d * cfg["mlp_ratio"]))
    if a.mlp_ratio is not None:
        new_hidden = int(round(d * a.mlp_ratio))
        if new_hidden < hidden:
            sys.exit(f"error: --mlp-ratio {a.mlp_ratio} gives {new_hidden} hidden units, fewer than the {hidden} there are")
        extra = new_hidden - hidden
        for k in [k for k in tensors if k.endswith(".mlp.fc1.weight")]:
            w, _ = unpack(tensors[k])  # [hidden, D], rows are hidden units
            tensors[k] = tensor([new_hidden, d], w + randn(extra * d))
            b, _ = unpack(tensors[k.replace(".weight", ".bias")])
            tensors[k.replace(".weight", ".bias")] = tensor([new_hidden], b + [0.0] * extra)
            k2 = k.replace("fc1", "fc2")
            w2, _ = unpack(tensors[k2])  # [D, hidden]: each row gets `extra` zero columns
            rows = [w2[r * hidden:(r + 1) * hidden] + [0.0] * extra for r in range(d)]
            tensors[k2] = tensor([d, new_hidden], [x for row in rows for x in row])
        cfg["mlp_ratio"] = a.mlp_ratio
        hidden = new_hidden

    if a.layers is not None:
        if a.layers < cfg["layers"]:
            sys.exit(f"error: --layers {a.layers} is fewer than the {cfg['layers']} there are")
        for layer in range(cfg["layers"], a.layers):
            for blk in blocks:
                p = f"layers.{layer}.{blk}."
                for ln in ("norm1", "norm2"):
                    tensors[p + ln + ".weight"] = tensor([d], [1.0] * d)
                    tensors[p + ln + ".bias"] = tensor([d], [0.0] * d)
                for lin in ("q", "k", "v"):
                    tensors[p + f"attn.{lin}.weight"] = tensor([d, d], randn(d * d))
                    tensors[p + f"attn.{lin}.bias"] = tensor([d], [0.0] * d)
                tensors[p + "attn.out.weight"] = tensor([d, d], [0.0] * (d * d))
                tensors[p + "attn.out.bias"] = tensor([d], [0.0] * d)
                tensors[p + "mlp.fc1.weight"] = tensor([hidden, d], randn(hidden * d))
                tensors[p + "mlp.fc1.bias"] = tensor([hidden], [0.0] * hidden)
                tensors[p + "mlp.fc2.weight"] = tensor([d, hidden], [0.0] * (d * hidden))
                tensors[p + "mlp.fc2.bias"] = tensor([d], [0.0] * d)
        cfg["layers"] = a.layers

    meta = dict(meta, **{"potr3d.config": json.dumps(cfg, separators=(",", ":"))})
    safetensors_file.write(a.out, tensors, meta)
    print(f"wrote {a.out}: {cfg['layers']} layers, mlp ratio {cfg['mlp_ratio']}, {len(tensors)} tensors")


if __name__ == "__main__":
    main()
