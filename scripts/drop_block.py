#!/usr/bin/env python3
"""A `Lifter::load` weights file with one mixing block (ipst or sjtt) left out of every layer.

    python3 scripts/drop_block.py WEIGHTS.safetensors ipst|sjtt OUT.safetensors

The loader refuses weights that hold tensors the config does not use, so a fine-tune of a
trained model without a block (the fine-tune ablations of docs/ablations.md) starts from this
file: the block's tensors removed and its switch set to false in the stored model config.
Standard library only.
"""
import json, os, struct, sys


def main():
    if len(sys.argv) != 4 or sys.argv[2] not in ("ipst", "sjtt"):
        sys.exit(__doc__.strip().splitlines()[2].strip())
    src, block, dst = sys.argv[1:]
    with open(src, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        head, data = json.loads(f.read(n)), f.read()
    meta = head.pop("__metadata__", {})
    if "potr3d.config" not in meta:
        sys.exit(f"error: {src}: not potr3d weights (no potr3d.config in the metadata)")
    dropped = [k for k in head if f".{block}." in k]
    if not dropped:
        sys.exit(f"error: {src}: holds no {block} tensors (is the block already off?)")
    out, blobs, off = {}, [], 0
    for k in sorted(k for k in head if k not in dropped):
        v = head[k]
        b = data[v["data_offsets"][0]:v["data_offsets"][1]]
        out[k] = {"dtype": v["dtype"], "shape": v["shape"], "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    model = json.loads(meta["potr3d.config"])
    model[block] = False
    out["__metadata__"] = dict(meta, **{"potr3d.config": json.dumps(model, separators=(",", ":"))})
    hdr = json.dumps(out, separators=(",", ":")).encode()
    hdr += b" " * (-len(hdr) % 8)
    tmp = dst + ".tmp"
    with open(tmp, "wb") as g:
        g.write(struct.pack("<Q", len(hdr)))
        g.write(hdr)
        for b in blobs:
            g.write(b)
    os.replace(tmp, dst)   # atomic: a half-written file never takes the name
    print(f"wrote {dst} ({len(dropped)} {block} tensors dropped, {len(blobs)} kept)")


if __name__ == "__main__":
    main()
