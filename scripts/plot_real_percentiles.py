#!/usr/bin/env python3
"""A picture of a lifted real track against the multi-view reference: the frames at the 10th,
50th and 90th percentile of PA-MPJPE, the model's pose similarity-aligned to the reference's,
seen along two world axes.

    python3 scripts/plot_real_percentiles.py POSES3D.json OUT.png "LABEL" [--data FOLDER]

POSES3D is a `potr3d lift` output of one camera of the trial, with the participant as the first
person (e.g. `ids.cam04_json.poses3d.json` from `scripts/multiview_check.py --out DIR`). Needs
numpy and matplotlib (not in .venv: `python3 -m venv /tmp/mpl && /tmp/mpl/bin/pip install
matplotlib numpy`).
"""
import argparse, json, os, sys
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import multiview_check as mv  # noqa: E402
import pose_coverage  # noqa: E402  (the reference, built as the check builds it)

# Bones of the 13 compared joints (mv.CMP order), with the shoulder and hip lines.
BONES = [(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6), (7, 8), (8, 9), (10, 11), (11, 12), (7, 10), (1, 4)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("poses3d")
    ap.add_argument("out")
    ap.add_argument("label")
    ap.add_argument("--data", default="tests/data/pose2sim-balancing")
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pred = {fr["frame"]: [np.array(p["joints"]) for p in fr["people"]] for fr in json.load(open(a.poses3d))["frames"]}
    scored = []
    for f, T in pose_coverage.reference_frames(a.data).items():
        if pred.get(f):
            A = mv.procrustes(pred[f][0][mv.CMP], T)
            scored.append((np.linalg.norm(A - T, axis=1).mean() * 1000, f, A, T))
    if not scored:
        sys.exit(f"error: {a.poses3d}: no frame shared with the reference")
    scored.sort(key=lambda s: s[0])
    picks = [scored[len(scored) // 10], scored[len(scored) // 2], scored[-max(1, len(scored) // 10)]]
    fig, axes = plt.subplots(2, 3, figsize=(12, 8))
    for c, (err, f, A, T) in enumerate(picks):
        for r, (i, j, name) in enumerate([(0, 2, "world x, z"), (1, 2, "world y, z")]):
            ax = axes[r][c]
            for X, col, lab in [(T, "k", "multi-view reference"), (A, "r", "model, similarity-aligned")]:
                for p, q in BONES:
                    ax.plot([X[p, i], X[q, i]], [X[p, j], X[q, j]], col, lw=2)
                ax.plot([], [], col, label=lab)
            ax.set_aspect("equal")
            ax.set_title(f"frame {f}: PA-MPJPE {err:.0f} mm ({name})")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{os.path.basename(a.poses3d)} as lifted by {a.label}: the 10th, 50th and 90th percentile frames")
    fig.tight_layout()
    tmp = a.out + ".tmp.png"
    fig.savefig(tmp, dpi=70)
    os.replace(tmp, a.out)   # atomic
    print(f"wrote {a.out}: PA-MPJPE of the three frames {[round(s[0]) for s in picks]} mm")


if __name__ == "__main__":
    main()
