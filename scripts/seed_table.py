"""Per-seed scores and their aggregate, from the ``summary.json`` that ``evaluate`` writes.

For runs whose per-episode tables were not kept (``report`` needs each run's episodes.csv), this
gives the per-seed table by step, the mean with its 95 % t-interval, and rliable's IQM over the
seeds' means with its stratified-bootstrap CI (runs x one task).

    python scripts/seed_table.py results/planner_46/seed{0,1,2,3,4} [--json PATH]

With ``--minus B1 B2 ...`` (one folder per seed, in the same order) it also gives each seed's
difference against its pair (a distilled model against its base, say) and their mean with its
95 % t-interval over the seeds.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from sb3_pointcloud.stats import iqm, t_interval

STEPS = (5, 10, 20, 50, 100)


def seed_row(folder: str) -> tuple[str, list[float]]:
    path = os.path.join(folder, "summary.json")
    if not os.path.isfile(path):
        raise SystemExit(f"{folder!r} holds no summary.json: give folders that `evaluate --out` wrote")
    agents = json.load(open(path))["agents"]
    if len(agents) != 1:
        raise SystemExit(f"{path}: expected one agent, got {sorted(agents)}")
    (name, s), = agents.items()
    mean = s["mean"]
    return name, [float(mean[t]) for t in STEPS] + [float(s["auc"]["mean"])]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+")
    p.add_argument("--json", default=None)
    p.add_argument("--minus", nargs="+", default=None, metavar="FOLDER", help="each seed's pair, in the same order")
    args = p.parse_args()
    if args.minus is not None and len(args.minus) != len(args.folders):
        raise SystemExit(f"--minus needs one folder per seed: {len(args.folders)} seeds, {len(args.minus)} pairs")
    rows = {folder: seed_row(folder) for folder in args.folders}
    scores = np.array([r for _, r in rows.values()])  # (seeds, steps + area)
    cols = [f"step {t}" for t in STEPS] + ["area"]
    print("| run | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for folder, (name, r) in rows.items():
        print(f"| {name} ({folder}) | " + " | ".join(f"{v:.1f}" for v in r) + " |")
    mean, half = t_interval(scores)
    if len(rows) < 2:
        print("- one seed: no interval over seeds (one seed is an anecdote)")
    else:
        print("| mean (95 % t-interval) | " + " | ".join(f"{m:.1f} ± {h:.1f}" for m, h in zip(mean, half)) + " |")
    agg = {c: {"mean": round(float(m), 2), "t95": round(float(h), 2),
               "iqm_over_seeds": [round(float(v), 2) for v in iqm(scores[:, i : i + 1])]}
           for i, (c, m, h) in enumerate(zip(cols, mean, half))}
    for c in ("step 100", "area"):
        point, low, high = agg[c]["iqm_over_seeds"]
        print(f"- {c}: IQM over the {len(rows)} seeds' means {point:.1f} [{low:.1f}, {high:.1f}]")
    difference = None
    if args.minus is not None:
        diffs = scores - np.array([seed_row(folder)[1] for folder in args.minus])
        print("| seed's difference | " + " | ".join(cols) + " |")
        print("|---" * (len(cols) + 1) + "|")
        for folder, pair, d in zip(args.folders, args.minus, diffs):
            print(f"| {folder} - {pair} | " + " | ".join(f"{v:+.1f}" for v in d) + " |")
        dm, dh = t_interval(diffs)
        if len(rows) > 1:
            print("| mean (95 % t-interval) | " + " | ".join(f"{m:+.1f} ± {h:.1f}" for m, h in zip(dm, dh)) + " |")
        difference = {c: {"mean": round(float(m), 2), "t95": round(float(h), 2)} for c, m, h in zip(cols, dm, dh)}
    if args.json:
        out = {"runs": {f: dict(zip(["agent", *cols], [n, *r])) for f, (n, r) in rows.items()}, "aggregate": agg}
        if difference is not None:
            out["minus"] = {"pairs": dict(zip(args.folders, args.minus)), "difference": difference}
        with open(args.json + ".tmp", "w") as f:
            json.dump(out, f, indent=1)
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    main()
