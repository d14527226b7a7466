#!/usr/bin/env python3
"""How far the real multi-view reference's poses are from every pose the data engine trains on.

For each pose of the real balancing trial (the multi-view reference of scripts/multiview_check.py,
13 joints), the PA-MPJPE (similarity-aligned, as the metric) to its nearest training pose. The
same for training poses against the poses of other motions, the figure a pose the training data
covers gets. Controls: a training pose against a database holding it (must be 0), and training
poses with Gaussian noise of the reference's size added (what the reference's own noise alone
would give). And the definition floor: each real pose's own bone directions on the training
skeleton's median bone lengths (hips, torso, shoulders, limbs), against the pose itself. A
lifter that drew every real pose exactly, on the skeleton it was trained to draw, would score
that PA-MPJPE, because the detectors place hips, shoulders and the torso's ends elsewhere than
the motion capture rigs do.

    .venv/bin/python scripts/pose_coverage.py target/release/potr3d --data ../shared/data/train \\
        --augment-config experiments/h10-limb-mix.json

Training poses come from `potr3d augment` (every 3rd frame of `--clips` clips of `--seed`), with
the augmentation config of a training config (its "augment" section), so a data-engine change
such as limb mixing shows in the figures. numpy only.
"""
import argparse, glob, json, os, subprocess, sys, tempfile
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import multiview_check as mv  # noqa: E402  (the reference is built exactly as the check builds it)


def pa_to_each(q, D):
    """PA-MPJPE (mm) of each database pose D (M, J, 3), similarity-aligned to the query q (J, 3)."""
    qc, Dc = q - q.mean(0), D - D.mean(1, keepdims=True)
    U, S, Vt = np.linalg.svd(np.einsum("mjk,jl->mkl", Dc, qc))
    d = np.sign(np.linalg.det(U @ Vt))
    S, U = S.copy(), U.copy()
    S[:, 2] *= d
    U[:, :, 2] *= d[:, None]
    s = S.sum(1) / (Dc ** 2).sum((1, 2))
    A = s[:, None, None] * np.einsum("mjk,mkl->mjl", Dc, U @ Vt)
    return np.linalg.norm(A - qc, axis=2).mean(1) * 1000


def nearest(queries, D, chunk=4000):
    return np.array([min(pa_to_each(q, D[i:i + chunk]).min() for i in range(0, len(D), chunk)) for q in queries])


def reference_frames(data):
    """{frame: (13, 3)} the multi-view reference of a single-person trial, in the compared
    joints, frames with every joint triangulated and plausible bones (as the check scores)."""
    cams = mv.read_qca(os.path.join(data, "Calib.qca.txt"), "pose2sim")
    dets = [mv.read_openpose(d)[0] for d in sorted(glob.glob(os.path.join(data, "cam*_json")))]
    frames = sorted(set().union(*[d.keys() for d in dets]))
    chosen_all = mv.associate(cams, dets, frames, set(range(len(cams))))
    views = set(range(len(cams))) - set(mv.inconsistent_cams(mv.epipolar_matrix(cams, dets, chosen_all)))
    ref, _ = mv.triangulate(cams, dets, mv.associate(cams, dets, frames, views), views)
    R = {f: T for f, T in ((f, mv.ref13(X)) for f, X in sorted(ref.items())) if np.isfinite(T).all()}
    bad = mv.implausible_frames(R, sorted(R))
    return {f: T for f, T in R.items() if f not in bad}


def reference_poses(data):
    return np.array(list(reference_frames(data).values()))


def definition_floor(R, lengths):
    """PA-MPJPE (mm) of each pose of R against itself redrawn on `lengths` (None: its own)."""
    return np.array([pa_to_each(X, mv.retarget(X, lengths or mv.bone_lengths(X))[None])[0] for X in R])


def row(name, v):
    return f"| {name} | {len(v)} | {v.mean():.1f} | {np.median(v):.1f} | {np.percentile(v, 90):.1f} |"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("binary")
    ap.add_argument("--data", default="../shared/data/train")
    ap.add_argument("--augment-config", help="a training config whose \"augment\" section the clips use (default: the engine's defaults)")
    ap.add_argument("--reference", default="tests/data/pose2sim-balancing")
    ap.add_argument("--clips", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--queries", type=int, default=300, help="training poses scored against other motions")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [a.binary, "augment", "--data", a.data, "--seed", str(a.seed), "--count", str(a.clips), "--out", os.path.join(tmp, "clips.json"), "--threads", "1"]
        if a.augment_config:
            json.dump(json.load(open(a.augment_config))["augment"], open(os.path.join(tmp, "augment.json"), "w"))
            cmd += ["--config", os.path.join(tmp, "augment.json")]
        print("$ " + " ".join(cmd), file=sys.stderr)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        clips = json.load(open(os.path.join(tmp, "clips.json")))["clips"]
    poses, motion = [], []
    for c in clips:
        for fr in c["truth"][::3]:
            for p in fr["people"]:
                poses.append(np.array(p["joints"])[mv.CMP])
                motion.append(c["people"][p["id"] - 1]["source"])
    P, motion = np.array(poses), np.array(motion)
    R = reference_poses(a.reference)
    qi = rng.choice(len(P), min(a.queries, len(P)), replace=False)
    real = nearest(R, P)
    other = np.array([nearest([P[i]], P[motion != motion[i]])[0] for i in qi])
    itself = nearest(P[qi[:20]], P)
    noisy = nearest(P[qi] + rng.normal(0, 0.024, P[qi].shape), P)   # about 38 mm mean joint error
    print(f"Nearest training pose, PA-MPJPE mm: {len(P)} poses of {len(set(motion))} motions ({a.clips} clips, seed {a.seed}"
          f"{', ' + a.augment_config if a.augment_config else ''}).\n")
    print("| query | poses | mean | median | p90 |\n|---|---|---|---|---|")
    print(row("real balancing trial (multi-view reference)", real))
    print(row("training pose vs other motions", other))
    print(row("control: training pose + 2.4 cm noise per axis vs all", noisy))
    print(row("control, must be 0: training pose vs all (itself included)", itself))
    print(row("definition floor: each real pose on the training skeleton's bone lengths", definition_floor(R, mv.bone_lengths(P))))
    print(row("control, must be 0: each real pose on its own bone lengths", definition_floor(R, None)))
    real_len, train_len = mv.bone_lengths(R), mv.bone_lengths(P)
    print("\nBone lengths, median m (the mid-shoulder is the shoulders' midpoint):\n")
    print("| bone | real reference | training | ratio |\n|---|---|---|---|")
    for e in mv.TREE:
        print(f"| {e[0]} - {e[1]} | {real_len[e]:.3f} | {train_len[e]:.3f} | {real_len[e] / train_len[e]:.2f} |")


if __name__ == "__main__":
    main()
