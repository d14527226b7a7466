#!/usr/bin/env python3
"""A `Lifter::load` weights file with one mixing block (ipst or sjtt) left out of every layer.

    python3 scripts/drop_block.py WEIGHTS.safetensors ipst|sjtt OUT.safetensors

The loader refuses weights that hold tensors the config does not use, so a fine-tune of a
trained model without a block (the fine-tune ablations of docs/ablations.md) starts from this
file: the block's tensors removed and its switch set to false in the stored model config.
Standard library only.
"""
import json, os, sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safetensors_file  # noqa: E402


def main():
    if len(sys.argv) != 4 or sys.argv[2] not in ("ipst", "sjtt"):
        sys.exit(__doc__.strip().splitlines()[2].strip())
    src, block, dst = sys.argv[1:]
    tensors, meta = safetensors_file.read(src)
    if "potr3d.config" not in meta:
        sys.exit(f"error: {src}: not potr3d weights (no potr3d.config in the metadata)")
    dropped = [k for k in tensors if f".{block}." in k]
    if not dropped:
        sys.exit(f"error: {src}: holds no {block} tensors (is the block already off?)")
    kept = {k: v for k, v in tensors.items() if k not in dropped}
    model = json.loads(meta["potr3d.config"])
    model[block] = False
    safetensors_file.write(dst, kept, dict(meta, **{"potr3d.config": json.dumps(model, separators=(",", ":"))}))
    print(f"wrote {dst} ({len(dropped)} {block} tensors dropped, {len(kept)} kept)")

if __name__ == "__main__":
    main()
