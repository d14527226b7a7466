#!/usr/bin/env python3
"""How the clip overlap of `potr3d lift` trades clips (time) against accuracy.

Makes long multi-person clips with the data engine (2D inputs with the default detector-noise
and occlusion model, and their 3D truth), lifts each with `potr3d lift --overlap O` for several
O, and prints per overlap the clips run per 100 frames, MPJPE rel, MPJVE rel (mm) and the
largest root-relative frame-to-frame step (the seams show there).

Usage: scripts/overlap_study.py POTR3D_BINARY DATA_DIR [--count 6] [--frames 270] [--seed 5]
(DATA_DIR: motion capture, e.g. ../shared/data/train; not the holdout, which is for evaluation
only.)
"""
import argparse, json, math, os, subprocess, sys, tempfile

p = argparse.ArgumentParser()
p.add_argument("binary")
p.add_argument("data")
p.add_argument("--count", type=int, default=6)
p.add_argument("--frames", type=int, default=270)
p.add_argument("--seed", type=int, default=5)
p.add_argument("--overlaps", default="0,3,6,9,13")
p.add_argument("--model", default="models/potr3d.onnx")
a = p.parse_args()

tmp = tempfile.mkdtemp(prefix="potr3d-overlap-")
cfg = os.path.join(tmp, "aug.json")
json.dump({"frames": a.frames, "persons_min": 2, "persons_max": 3}, open(cfg, "w"))
aug = os.path.join(tmp, "clips.json")
subprocess.run([a.binary, "augment", "--data", a.data, "--config", cfg, "--seed", str(a.seed), "--count", str(a.count), "--out", aug],
               check=True, stdout=subprocess.DEVNULL)
clips = json.load(open(aug))["clips"]
T_MAX = 27


def rel(joints):
    r = joints[0]
    return [[j[c] - r[c] for c in range(3)] for j in joints]


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


print(f"{len(clips)} clips of {a.frames} frames, 2 to 3 persons, seed {a.seed}, model {a.model}")
print("| overlap | clips per 100 frames | MPJPE rel (mm) | MPJVE rel (mm) | largest step (mm) |")
print("|---|---|---|---|---|")
for ov in [int(x) for x in a.overlaps.split(",")]:
    err, n, verr, vn, step, nclips = 0.0, 0, 0.0, 0, 0.0, 0
    for ci, c in enumerate(clips):
        inp = os.path.join(tmp, f"c{ci}.tracks2d.json")
        json.dump(c["tracks"], open(inp, "w"))
        out = os.path.join(tmp, f"c{ci}.o{ov}.json")
        subprocess.run([a.binary, "lift", inp, "--model", a.model, "--out", out, "--overlap", str(ov), "--threads", "1"],
                       check=True, stdout=subprocess.DEVNULL)
        frames = len(c["tracks"]["frames"])
        stride = T_MAX - ov
        nclips += 1 + max(0, math.ceil((frames - T_MAX) / stride))
        pred = {f["frame"]: {q["id"]: rel(q["joints"]) for q in f["people"]} for f in json.load(open(out))["frames"]}
        truth = {f["frame"]: {q["id"]: rel(q["joints"]) for q in f["people"]} for f in c["truth"]}
        for fr, people in truth.items():
            for pid, tj in people.items():
                pj = pred.get(fr, {}).get(pid)
                if pj is None:
                    continue
                for k in range(1, len(tj)):
                    err += dist(pj[k], tj[k]); n += 1
                prev_p, prev_t = pred.get(fr - 1, {}).get(pid), truth.get(fr - 1, {}).get(pid)
                if prev_p is not None and prev_t is not None:
                    for k in range(1, len(tj)):
                        vp = [x - y for x, y in zip(pj[k], prev_p[k])]
                        vt = [x - y for x, y in zip(tj[k], prev_t[k])]
                        verr += dist(vp, vt); vn += 1
                        step = max(step, dist(pj[k], prev_p[k]))
    total = sum(len(c["tracks"]["frames"]) for c in clips)
    print(f"| {ov} | {100 * nclips / total:.2f} | {1e3 * err / n:.1f} | {1e3 * verr / vn:.2f} | {1e3 * step:.0f} |")
