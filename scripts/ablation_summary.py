#!/usr/bin/env python3
"""Summary tables of the ablation study (docs/ablations.md) from the eval JSON files that
scripts/ablations.sh writes to experiments/ablations/results/. Prints markdown."""
import json
import os
import sys

RESULTS = os.path.join(os.path.dirname(__file__), "..", "experiments", "ablations", "results")
BLOCKS = [("full", "full model (SPST + IPST + SJTT)"), ("full-seed2", "full model, seed 2 (run-to-run spread)"), ("no-ipst", "without IPST"), ("no-sjtt", "without SJTT")]
AUGMENTS = [("aug-pt", "PT"), ("aug-pt-pr", "PT + PR"), ("aug-pt-pr-gpt", "PT + PR + GPT"), ("full", "PT + PR + GPT + GPR (all four)"), ("full-seed2", "all four, seed 2")]
COLUMNS = [("mpjpe_abs_mm", "MPJPE abs"), ("mpjpe_rel_mm", "MPJPE rel"), ("mpjve_abs_mm", "MPJVE abs"), ("mpjve_rel_mm", "MPJVE rel"), ("pck_abs", "PCK_abs %"), ("pck_rel", "PCK_rel %")]


def load(variant, protocol):
    path = os.path.join(RESULTS, f"{variant}.{protocol}.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def table(rows, protocol, subset):
    out = [f"| variant | " + " | ".join(c[1] for c in COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for variant, label in rows:
        d = load(variant, protocol)
        if d is None:
            out.append(f"| {label} | " + " | ".join("not run" for _ in COLUMNS) + " |")
            continue
        m = d[subset]
        out.append(f"| {label} | " + " | ".join(f"{m[k]:.1f}" for k, _ in COLUMNS) + " |")
    return "\n".join(out)


def main():
    for title, rows in [("Blocks", BLOCKS), ("Augmentations", AUGMENTS)]:
        for protocol in ["unseen-views", "holdout"]:
            for subset in ["all", "occluded"]:
                print(f"### {title}: {protocol}, {subset} joints (mm unless %)\n")
                print(table(rows, protocol, subset))
                print()


if __name__ == "__main__":
    sys.exit(main())
