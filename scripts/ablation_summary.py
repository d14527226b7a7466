#!/usr/bin/env python3
"""Summary tables of an ablation study (docs/ablations.md) from the eval JSON files that
scripts/ablations.sh writes to experiments/STUDY/results/. Prints markdown.

    python3 scripts/ablation_summary.py [STUDY]     (ablations-ft by default; or ablations)
"""
import json
import os
import sys

BLOCKS = [("full", "full model (SPST + IPST + SJTT)"), ("full-seed2", "full model, seed 2 (run-to-run spread)"), ("no-ipst", "without IPST"), ("no-sjtt", "without SJTT")]
AUGMENTS = [("aug-pt", "PT"), ("aug-pt-pr", "PT + PR"), ("aug-pt-pr-gpt", "PT + PR + GPT"), ("aug-pt-pr-gpt-seed2", "PT + PR + GPT, seed 2"), ("full", "PT + PR + GPT + GPR (all four)"), ("full-seed2", "all four, seed 2")]
# New data-engine parts, each against the control (the full model, seeds 1 and 2).
DATA = [("full", "control (the shipped recipe)"), ("full-seed2", "control, seed 2"), ("trunk-bend", "+ trunk bending (p 0.3, -20 to 90 degrees)"),
        ("bone-scale", "+ bone scaling (each bone pair x U[0.9, 1.1])")]
# Capacity (tenth session): the shipped model grown in place by scripts/grow_model.py (the same
# function at step 0), against the same controls.
CAPACITY = [("full", "control (D 64, L 3, MLP ratio 2)"), ("full-seed2", "control, seed 2"), ("deeper-l4", "+ a fourth layer (L 4)"),
            ("wider-mlp4", "+ MLP ratio 4")]
# The first study's eval files predate some columns; those print as "-".
COLUMNS = [("mpjpe_abs_mm", "MPJPE abs"), ("mpjpe_rel_mm", "MPJPE rel"), ("pa_mpjpe_mm", "PA-MPJPE"), ("mpjve_abs_mm", "MPJVE abs"), ("mpjve_rel_mm", "MPJVE rel"),
           ("pck_abs", "PCK_abs %"), ("pck_rel", "PCK_rel %"), ("shoulder_ratio", "shoulder ratio"), ("hip_ratio", "hip ratio"), ("root_depth_bias_pct", "depth bias %")]
PROTOCOLS = {"ablations": ["unseen-views", "holdout"], "ablations-ft": ["val", "unseen-views", "holdout"]}


def load(results, variant, protocol):
    path = os.path.join(results, f"{variant}.{protocol}.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def cell(m, key):
    if key not in m:
        return "-"
    return f"{m[key]:.2f}" if key.endswith("ratio") else f"{m[key]:.1f}"


def table(results, rows, protocol, subset):
    out = ["| variant | " + " | ".join(c[1] for c in COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for variant, label in rows:
        d = load(results, variant, protocol)
        if d is None:
            out.append(f"| {label} | " + " | ".join("not run" for _ in COLUMNS) + " |")
            continue
        out.append(f"| {label} | " + " | ".join(cell(d[subset], k) for k, _ in COLUMNS) + " |")
    # The baselines are the same clips for every variant; the full model's file carries them.
    d = load(results, "full", protocol)
    for name, label in [("flat", "baseline: flat skeleton"), ("linear", "baseline: linear lifter")]:
        if subset == "all" and d is not None and name in d.get("baselines", {}):
            out.append(f"| {label} | " + " | ".join(cell(d["baselines"][name], k) for k, _ in COLUMNS) + " |")
    return "\n".join(out)


def main():
    study = sys.argv[1] if len(sys.argv) > 1 else "ablations-ft"
    if study not in PROTOCOLS:
        sys.exit(f"error: unknown study {study!r} (one of {', '.join(PROTOCOLS)})")
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "experiments", study, "results")
    groups = [("Blocks", BLOCKS), ("Augmentations", AUGMENTS)] + ([("Data engine", DATA), ("Capacity", CAPACITY)] if study == "ablations-ft" else [])
    for title, rows in groups:
        for protocol in PROTOCOLS[study]:
            for subset in ["all", "occluded"]:
                print(f"### {title}: {protocol}, {subset} joints (mm unless % or ratio)\n")
                print(table(results, rows, protocol, subset))
                print()


if __name__ == "__main__":
    sys.exit(main())
