"""The markdown table of every agent under one scene's protocol folder, best mean first.

    python scripts/scene_table.py results/baselines_MultiRoom

Reads ``<folder>/<agent>/summary.json`` (``evaluate --out``); written by scene_baselines.sh and
scene_agent.sh.
"""
import glob
import json
import os
import sys


def table(folder: str) -> str:
    rows = []
    for path in sorted(glob.glob(os.path.join(folder, "*", "summary.json"))):
        with open(path) as f:
            summary = json.load(f)
        rows += [(a["final_points"]["mean"], name, a) for name, a in summary["agents"].items()]
    if not rows:
        raise SystemExit(f"no <agent>/summary.json under {folder!r}")
    lines = [f"| agent ({os.path.basename(os.path.normpath(folder))}) | \\|T\\|+\\|F\\| at step 100 | IQM "
             "| area under the curve | first target at step |", "|---|---|---|---|---|"]
    for _, name, a in sorted(rows, key=lambda r: -r[0]):
        fp, auc, ft = a["final_points"], a["auc"], a["time_to_first_target"]["mean"]
        lines.append(f"| {name} | {fp['mean']:.1f} ± {fp['ci95']:.1f} | {fp['iqm']:.1f} "
                     f"| {auc['mean']:.1f} ± {auc['ci95']:.1f} | {ft if ft is None else round(ft, 1)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python scripts/scene_table.py results/baselines_<scene>")
    print(table(sys.argv[1]))
