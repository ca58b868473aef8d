"""The main job's report over training seeds: each seed, and rliable's aggregates across runs.

Reads an ``evaluate`` output (``episodes.csv``: the same layouts for every agent) that holds a
reference agent (greedy) and one model per training seed, and writes a markdown table and a
JSON file: per seed, the mean points at the last step and the area under the curve (mean
points over steps 1..T); over seeds, their mean with a 95 % t-interval, the IQM across
runs x layouts with a stratified-bootstrap CI (rliable), and the probability of improvement
over the reference (rliable: P(X_m > Y_m) averaged over layouts m).

    python scripts/main_report.py results/main_seeds --reference greedy --models 'seed*'

Several evaluation folders (run with the same ``--seed``, so the same layouts) are merged.
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import json
import os
import sys

import numpy as np

from sb3_pointcloud import stats
from sb3_pointcloud.io import atomic_write


def load(path: str) -> dict[str, dict[str, np.ndarray]]:
    """agent -> {"final": (episodes,), "auc": (episodes,), "points": (episodes, T + 1)} from episodes.csv."""
    pts: dict[str, dict[int, dict[int, float]]] = {}
    with open(os.path.join(path, "episodes.csv")) as f:
        for r in csv.DictReader(f):
            pts.setdefault(r["agent"], {}).setdefault(int(r["episode"]), {})[int(r["step"])] = float(r["points"])
    out = {}
    for agent, eps in pts.items():
        rows = [np.array([steps[t] for t in sorted(steps)]) for _, steps in sorted(eps.items())]
        m = np.stack(rows)  # (episodes, T + 1)
        out[agent] = {"final": m[:, -1], "auc": m[:, 1:].mean(axis=1), "points": m}
    return out


def aggregate(models: dict[str, dict[str, np.ndarray]], ref: dict[str, np.ndarray], reps: int = 2000) -> dict:
    res = {}
    for key in ("final", "auc"):
        x = np.stack([m[key] for m in models.values()])  # (runs, layouts)
        y = ref[key][None, :]
        point, lo, hi = stats.iqm(x, reps=reps)
        per_seed = x.mean(axis=1)
        mean, half = (float(v) for v in stats.t_interval(per_seed))
        res[key] = {
            "per_seed": [round(float(v), 2) for v in per_seed],
            "mean_over_seeds": round(mean, 2), "ci95_over_seeds": round(half, 2),
            "iqm": round(point, 2),
            "iqm_ci": [round(lo, 2), round(hi, 2)],
            "reference_mean": round(float(y.mean()), 2),
            "prob_improvement": round(stats.probability_of_improvement(x, y, reps=reps)[0], 3),
            "seeds_above_reference_mean": int((per_seed > y.mean()).sum()),
        }
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("evaluation", nargs="+", help="evaluate --out folders (the same layouts)")
    p.add_argument("--reference", default="greedy")
    p.add_argument("--models", nargs="+", default=["*seed*"], help="agent-label patterns of the seeds' models")
    p.add_argument("--out", default=None, help="report.json / report.md folder (default: the evaluation's)")
    a = p.parse_args()
    runs = {}
    for folder in a.evaluation:
        runs.update(load(folder))
    if a.reference not in runs:
        raise SystemExit(f"--reference {a.reference!r} is not in {sorted(runs)}")
    models = {k: v for k, v in runs.items() if k != a.reference and any(fnmatch.fnmatch(k, pat) for pat in a.models)}
    if not models:
        raise SystemExit(f"--models {a.models} match no agent of {sorted(runs)}")
    agg = aggregate(models, runs[a.reference])
    out = a.out or a.evaluation[0]
    lines = ["| model | points at the last step | area under the curve |", "|---|---|---|"]
    for name, m in models.items():
        lines.append(f"| {name} | {m['final'].mean():.1f} | {m['auc'].mean():.1f} |")
    f, u = agg["final"], agg["auc"]
    lines += [
        f"| **mean over {len(models)} seeds** (95 % CI) | **{f['mean_over_seeds']:.1f} ± {f['ci95_over_seeds']:.1f}** | "
        f"**{u['mean_over_seeds']:.1f} ± {u['ci95_over_seeds']:.1f}** |",
        f"| IQM over runs x layouts (95 % CI) | {f['iqm']:.1f} [{f['iqm_ci'][0]:.1f}, {f['iqm_ci'][1]:.1f}] | "
        f"{u['iqm']:.1f} [{u['iqm_ci'][0]:.1f}, {u['iqm_ci'][1]:.1f}] |",
        f"| {a.reference} | {f['reference_mean']:.1f} | {u['reference_mean']:.1f} |",
        f"| P(improvement over {a.reference}) | {f['prob_improvement']:.3f} | {u['prob_improvement']:.3f} |",
        f"| seeds above {a.reference}'s mean | {f['seeds_above_reference_mean']} of {len(models)} | "
        f"{u['seeds_above_reference_mean']} of {len(models)} |",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    atomic_write(os.path.join(out, "report.json"),
                 lambda fh: json.dump({"reference": a.reference, "models": list(models), **agg}, fh, indent=1))
    atomic_write(os.path.join(out, "report.md"), lambda fh: fh.write(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
