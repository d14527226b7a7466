"""Reading and writing safetensors files with the standard library only: the helpers of
scripts/checkpoint_weights.py and scripts/drop_block.py."""
import json, os, struct


def read(path):
    """(tensors, metadata): tensors as {name: (dtype, shape, bytes)}."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        head, data = json.loads(f.read(n)), f.read()
    meta = head.pop("__metadata__", {})
    tensors = {k: (v["dtype"], v["shape"], data[v["data_offsets"][0]:v["data_offsets"][1]]) for k, v in head.items()}
    return tensors, meta


def write(path, tensors, meta):
    """Writes {name: (dtype, shape, bytes)} with `meta`, in name order, atomically: a
    half-written file never takes the name."""
    head, blobs, off = {}, [], 0
    for k in sorted(tensors):
        dtype, shape, b = tensors[k]
        head[k] = {"dtype": dtype, "shape": shape, "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    head["__metadata__"] = meta
    hdr = json.dumps(head, separators=(",", ":")).encode()
    hdr += b" " * (-len(hdr) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as g:
        g.write(struct.pack("<Q", len(hdr)))
        g.write(hdr)
        for b in blobs:
            g.write(b)
    os.replace(tmp, path)
