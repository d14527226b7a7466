#!/usr/bin/env python3
"""Lift 2D keypoints to metric 3D poses with the shipped potr3d.onnx in onnxruntime: no Rust.

    python examples/onnxruntime_lift.py models/potr3d.onnx tracks.json [--out poses.json]

`tracks.json` is a potr3d.tracks2d.v1 file (body15 keypoints in pixels, with a camera) of at
most T_max frames (the model's clip length, 27 for the shipped model); longer videos are cut
into overlapping clips and blended, which `potr3d lift` does for you. What goes in and out is
the model's own contract, read from the file's metadata:

    keypoints  [B, T, N, K, 2]  pixels            joints_cam [B, T, N, K, 3]  metres, camera space
    confidence [B, T, N, K]     0..1              (x right, y down, z forward)
    intrinsics [B, 4]           fx, fy, cx, cy
    image_size [B, 2]           width, height

Needs numpy and onnxruntime (`pip install onnxruntime numpy`).
"""
import argparse
import json

import numpy as np
import onnxruntime as ort


def lift(model_path, tracks):
    session = ort.InferenceSession(model_path, providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    t_max, k = int(meta["potr3d.t_max"]), len(json.loads(meta["potr3d.joints"]))
    frames = tracks["frames"]
    if len(frames) > t_max:
        raise SystemExit(f"{len(frames)} frames: this example lifts one clip of at most {t_max}; use potr3d lift for longer videos")
    if tracks.get("layout", "body15") != "body15":
        raise SystemExit("this example reads body15 keypoints (potr3d lift --tracks-out writes them from any input)")
    # One slot per person id, in increasing order; a person absent from a frame has confidence 0.
    ids = sorted({p["id"] for f in frames for p in f["people"]})
    t, n = len(frames), len(ids)
    keypoints = np.zeros((1, t, n, k, 2), np.float32)
    confidence = np.zeros((1, t, n, k), np.float32)
    for ti, f in enumerate(frames):
        for p in f["people"]:
            kp = np.asarray(p["keypoints"], np.float32)  # [K, 3]: x, y, score
            keypoints[0, ti, ids.index(p["id"])] = kp[:, :2]
            confidence[0, ti, ids.index(p["id"])] = kp[:, 2]
    cam = tracks["camera"]
    image = tracks["image"]
    feeds = {
        "keypoints": keypoints,
        "confidence": confidence,
        "intrinsics": np.array([[cam["fx"], cam["fy"], cam["cx"], cam["cy"]]], np.float32),
        "image_size": np.array([[image["width"], image["height"]]], np.float32),
    }
    (joints,) = session.run(["joints_cam"], feeds)
    return {
        "joints": json.loads(meta["potr3d.joints"]),
        "frames": [
            {
                "frame": f["frame"],
                "people": [{"id": p["id"], "joints": joints[0, ti, ids.index(p["id"])].tolist()} for p in f["people"]],
            }
            for ti, f in enumerate(frames)
        ],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("tracks")
    ap.add_argument("--out")
    a = ap.parse_args()
    with open(a.tracks) as f:
        poses = lift(a.model, json.load(f))
    text = json.dumps(poses)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)
    else:
        print(text)


if __name__ == "__main__":
    main()
