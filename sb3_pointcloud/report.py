"""One report over any set of ``evaluate`` runs: the headline table, rliable's aggregates, a figure.

``python -m sb3_pointcloud report DIR [DIR ...] --reference greedy --models '*seed*' --out OUT``

Reads each folder's ``episodes.csv`` (the same layouts for every agent: run with the same
``--seed``), groups the agents whose label matches ``--models`` as the training seeds of one
agent, and writes to ``--out``:

- ``report.md`` / ``report.json``: for each seed, the reference and every other agent, the mean
  points at steps 5, 10, 20, 50 and the last, and the area under the curve (mean points over steps
  1..T); over the seeds, their mean with a 95 % t-interval, the IQM over runs x layouts with a
  stratified-bootstrap CI, and the probability of improvement over the reference (rliable);
- ``curves.png``: mean points against steps, the seeds' mean with its band against each other agent.
"""

from __future__ import annotations

import csv
import fnmatch
import json
import os

import numpy as np

from . import stats
from .io import atomic_write

STEPS = (5, 10, 20, 50)  # the table's early columns; the last step and the area follow


def load_episodes(path: str) -> dict[str, np.ndarray]:
    """agent -> (episodes, T + 1) points per step, from an ``evaluate`` folder's episodes.csv."""
    file = os.path.join(path, "episodes.csv")
    if not os.path.isfile(file):
        raise ValueError(f"{path!r} holds no episodes.csv: give folders that `evaluate --out` wrote")
    pts: dict[str, dict[int, dict[int, float]]] = {}
    with open(file, newline="") as f:
        for r in csv.DictReader(f):
            pts.setdefault(r["agent"], {}).setdefault(int(r["episode"]), {})[int(r["step"])] = float(r["points"])
    return {agent: np.stack([np.array([steps[t] for t in sorted(steps)]) for _, steps in sorted(eps.items())])
            for agent, eps in pts.items()}


def load_runs(paths: list[str]) -> dict[str, np.ndarray]:
    """The agents of several folders merged; an agent in two folders is refused, as are unequal layouts."""
    runs: dict[str, np.ndarray] = {}
    for path in paths:
        for agent, m in load_episodes(path).items():
            if agent in runs:
                raise ValueError(f"agent {agent!r} appears in more than one folder (the second: {path!r})")
            runs[agent] = m
    shapes = {m.shape for m in runs.values()}
    if len(shapes) > 1:
        raise ValueError(f"the folders hold different episode counts or lengths {sorted(shapes)}: "
                         "evaluate them with the same --episodes, --steps and --seed")
    return runs


def row(points: np.ndarray) -> dict[str, float]:
    """Mean points at the table's steps (those the episodes reach), the last step, and the area."""
    t_max = points.shape[1] - 1
    out = {f"step {t}": float(points[:, t].mean()) for t in STEPS if t < t_max}
    out[f"step {t_max}"] = float(points[:, -1].mean())
    out["area"] = float(points[:, 1:].mean())
    return out


def aggregate(models: dict[str, np.ndarray], ref: np.ndarray, reps: int = 2000) -> dict:
    """Over seeds, for the last step and the area: per-seed means, their mean and t-interval, the IQM
    over runs x layouts with its CI, and P(improvement over the reference) (rliable)."""
    res = {}
    for key, take in (("final", lambda m: m[:, -1]), ("auc", lambda m: m[:, 1:].mean(axis=1))):
        x = np.stack([take(m) for m in models.values()])  # (runs, layouts)
        y = take(ref)[None, :]
        point, lo, hi = stats.iqm(x, reps=reps)
        per_seed = x.mean(axis=1)
        mean, half = (float(v) for v in stats.t_interval(per_seed))
        res[key] = {
            "per_seed": [round(float(v), 2) for v in per_seed],
            "mean_over_seeds": round(mean, 2), "ci95_over_seeds": round(half, 2),
            "iqm": round(point, 2), "iqm_ci": [round(lo, 2), round(hi, 2)],
            "reference_mean": round(float(y.mean()), 2),
            "prob_improvement": round(stats.probability_of_improvement(x, y, reps=reps)[0], 3),
            "seeds_above_reference_mean": int((per_seed > y.mean()).sum()),
        }
    return res


def _markdown(table: dict[str, dict[str, float]], agg: dict, reference: str, n_seeds: int,
              extra: dict[str, dict[str, str]] | None = None) -> str:
    cols = list(next(iter(table.values())))
    extra_cols = sorted({c for v in (extra or {}).values() for c in v})
    lines = ["| agent | " + " | ".join(cols + extra_cols) + " |", "|---" * (1 + len(cols) + len(extra_cols)) + "|"]
    for name, r in table.items():
        more = [(extra or {}).get(name, {}).get(c, "") for c in extra_cols]
        lines.append(f"| {name} | " + " | ".join([f"{r[c]:.1f}" for c in cols] + more) + " |")
    f, u = agg["final"], agg["auc"]
    lines += ["", f"Over {n_seeds} seed(s), at the last step and in area:", ""]
    if n_seeds > 1:
        lines.append(f"- mean over seeds (95 % t-interval): {f['mean_over_seeds']:.1f} ± {f['ci95_over_seeds']:.1f}, "
                     f"{u['mean_over_seeds']:.1f} ± {u['ci95_over_seeds']:.1f}")
    else:
        lines.append("- one seed: no interval over seeds (one seed is an anecdote; train at least 3)")
    lines += [f"- IQM over runs x layouts (95 % CI): {f['iqm']:.1f} [{f['iqm_ci'][0]:.1f}, {f['iqm_ci'][1]:.1f}], "
              f"{u['iqm']:.1f} [{u['iqm_ci'][0]:.1f}, {u['iqm_ci'][1]:.1f}]",
              f"- P(improvement over {reference}): {f['prob_improvement']:.3f}, {u['prob_improvement']:.3f}",
              f"- seeds above {reference}'s mean: {f['seeds_above_reference_mean']} of {n_seeds}, "
              f"{u['seeds_above_reference_mean']} of {n_seeds}"]
    return "\n".join(lines) + "\n"


def plot_curves(models: dict[str, np.ndarray], others: dict[str, np.ndarray], path: str) -> None:
    """Mean points against steps: the seeds' mean with its 95 % t-band, each other agent's mean."""
    from .plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    per_seed = np.stack([m.mean(axis=0) for m in models.values()])  # (seeds, T + 1)
    mean, half = stats.t_interval(per_seed) if len(per_seed) > 1 else (per_seed[0], np.zeros_like(per_seed[0]))
    steps = np.arange(per_seed.shape[1])
    ax.plot(steps, mean, color="C0", label=f"agent ({len(models)} seed{'s' if len(models) > 1 else ''})")
    ax.fill_between(steps, mean - half, mean + half, color="C0", alpha=0.25)
    for i, (name, m) in enumerate(others.items()):
        ax.plot(steps, m.mean(axis=0), color=f"C{i + 1}", ls="--", label=name)
    ax.set(xlabel="step", ylabel="mean points (targets + floor)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(paths: list[str], out: str, reference: str = "greedy", models: tuple[str, ...] = ("*seed*",),
           extra: dict[str, dict[str, str]] | None = None, reps: int = 2000) -> str:
    """Write report.md, report.json and curves.png to ``out``; return the markdown.

    :param paths: ``evaluate --out`` folders over the same layouts
    :param out: the folder to write to (made if missing)
    :param reference: the agent the seeds are compared with
    :param models: label patterns (fnmatch) of the seeds' models
    :param extra: more columns by agent (e.g. CPU-minutes), as text
    :param reps: bootstrap replicates of the intervals
    """
    runs = load_runs(paths)
    if reference not in runs:
        raise ValueError(f"reference {reference!r} is not among the agents {sorted(runs)}")
    seeds = {k: v for k, v in runs.items() if k != reference and any(fnmatch.fnmatch(k, p) for p in models)}
    if not seeds:
        raise ValueError(f"models {list(models)} match no agent of {sorted(runs)}")
    others = {k: v for k, v in runs.items() if k not in seeds}
    agg = aggregate(seeds, runs[reference], reps=reps)
    table = {k: row(v) for k, v in seeds.items()}
    if len(seeds) > 1:
        mean = np.stack([m.mean(axis=0) for m in seeds.values()]).mean(axis=0)[None, :]
        table[f"mean over {len(seeds)} seeds"] = row(mean)
    table.update({k: row(v) for k, v in others.items()})
    text = _markdown(table, agg, reference, len(seeds), extra)
    os.makedirs(out, exist_ok=True)
    payload = {"reference": reference, "models": list(seeds), "table": table, **agg, "extra": extra or {}}
    atomic_write(os.path.join(out, "report.json"), lambda fh: json.dump(payload, fh, indent=1))
    atomic_write(os.path.join(out, "report.md"), lambda fh: fh.write(text))
    plot_curves(seeds, others, os.path.join(out, "curves.png"))
    return text


def add_parser(sub) -> None:
    r = sub.add_parser("report", help="the headline table, rliable intervals and curves over evaluate runs")
    r.add_argument("evaluations", nargs="+", help="evaluate --out folders, over the same layouts")
    r.add_argument("--reference", default="greedy", help="the agent to compare with (default greedy)")
    r.add_argument("--models", nargs="+", default=["*seed*"], help="label patterns of the seeds' models")
    r.add_argument("--out", default=None, help="folder for report.md, report.json, curves.png (default: the first)")
    r.add_argument("--reps", type=int, default=2000, help="bootstrap replicates")
    r.set_defaults(func=_cmd)


def _cmd(args) -> int:
    print(report(args.evaluations, args.out or args.evaluations[0], args.reference, tuple(args.models),
                 reps=args.reps), end="")
    return 0
