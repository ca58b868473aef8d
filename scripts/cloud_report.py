"""Issue 23's ablation report: each variant over its training seeds, against greedy and lookahead-2
on the same layouts (1000-1029, not the protocol's), with the CPU time of each training run.

    python scripts/cloud_report.py results/cloud_ablation [--reps 2000]   # report.md, report.json, *.png

Reads ``<variant>/seed<S>/eval/episodes.csv`` (plain play: masked, deterministic), ``cpu.txt``
(user, system and wall seconds of the training process, one line per process of a resumed run)
and ``evaluations_cpu.json`` (the training run's own masked evaluations, 5 episodes each, against
its process CPU time), ``area_curve.json`` where a run's snapshots were played on the layouts
(``scripts/area_curve.py``: the CPU minutes to greedy's area, and ``area_curve.png``), and
``baselines/episodes.csv``. A second table gives each variant's points at a few steps against greedy's (where
the area is won or lost), a third each run's weight averages (``eval_wa<decay>/``, cloud_ablation.sh's
WEIGHT_AVERAGE) beside its final model, paired. ``old_new_curve.png`` puts the old default (``base``, plain TD) beside
the 40k default and the shipped one over their seeds (and the gain head on rewards alone): the training evaluations and
the snapshots' area against CPU minutes, the mean over seeds with their range, and the shipped weight average's area
(what the shipped config deploys) as a point at the end of its training.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import textwrap

import numpy as np
from main_report import load

from sb3_pointcloud import stats
from sb3_pointcloud.io import atomic_write

SIGNALS = {"base": "plain TD", "base_rerun": "plain TD", "term": "plain TD", "reward": "TD + reward labels (no simulator)",
           "peek": "TD + simulator labels (peek)", "peek_term": "TD + simulator labels (peek)",
           "nstep10_peek": "TD + simulator labels (peek)", "peek_term_f25": "TD + simulator labels (peek, 1 step in 4)",
           "peek_term_main": "TD + simulator labels (peek)", "peek_term_tf8": "TD + simulator labels (peek)",
           "peek_term_margin": "TD + simulator labels (peek: gains and the greedy action)",
           "peek_term_n10": "TD + simulator labels (peek)", "peek_term_raster": "TD + simulator labels (peek)",
           "term_raster": "plain TD", "peek_term_grid": "TD + simulator labels (peek)",
           "peek_term_raster_eg50": "TD + simulator labels (peek) + the greedy teacher in exploration",
           "peek_term_grid_eg50": "TD + simulator labels (peek) + the greedy teacher in exploration",
           "peek_term_raster_split": "TD + simulator labels (peek)",
           "peek_term_raster_frontier": "TD + simulator labels (peek)", "peek_term_raster_g90": "TD + simulator labels (peek)",
           "peek_term_raster_c4": "TD + simulator labels (peek)", "term_raster_reward": "TD + reward labels (no simulator)",
           "peek_term_margin_fade": "TD + simulator labels (peek: gains and the greedy action)",
           "peek_term_raster_n20": "TD + simulator labels (peek)", "peek_term_raster_50k": "TD + simulator labels (peek)",
           "peek_term_raster_50k_n1": "TD + simulator labels (peek)",
           "peek_term_raster_50k_adv": "TD + simulator labels (peek)",
           "peek_term_raster_50k_seen2": "TD + simulator labels (the seen twin's two-step values)",
           "peek_term_raster_50k_seen2_early": "TD + simulator labels (the seen twin's two-step values; "
                                               "lookahead-2-seen's action as the margin's teacher, first 20 steps)",
           "peek_term_raster_50k_demo": "TD + simulator labels (peek) + teacher episodes (lookahead-2-seen's "
                                        "first 5000 steps, the margin's teacher)",
           "peek_term_raster_50k_demo_td": "TD + simulator labels (peek) + teacher episodes (lookahead-2-seen's "
                                           "first 5000 steps, no margin)",
           "peek_term_raster_pose": "TD + simulator labels (peek)",
           "peek_term_raster_tf2": "TD + simulator labels (peek)",
           "peek_term_raster_30k_tf2": "TD + simulator labels (peek)", "peek_term_raster_40k_tf2": "TD + simulator labels (peek)",
           "peek_term_raster_lr5": "TD + simulator labels (peek)",
           "peek_term_raster_50k_ef20": "TD + simulator labels (peek)",
           "peek_term_raster_50k_ef80": "TD + simulator labels (peek)",
           "peek_term_raster_seen2_margin": "TD + simulator labels (the seen twin's two-step values; lookahead-2-seen's "
                                            "action as the margin's teacher)",
           "peek_term_raster_seen2_margin_fade": "TD + simulator labels (the seen twin's two-step values; "
                                                 "lookahead-2-seen's action as the margin's teacher, faded out)"}
DESCRIPTION = {"base": "plain TD, the old default (time limits bootstrap)",
               "base_rerun": "base retrained in session 21 at 167a600 with snapshots (the same config and seed; "
                             "float paths changed since fd25bae, so another run)",
               "term": "time limits as terminals",
               "peek": "gain head, peek labels", "peek_term": "gain head (peek labels) + time limits as terminals",
               "peek_term_main": "peek_term retrained: the protocol's main seeds of peek_term (results/peek_term_seeds)",
               "peek_term_f25": "peek_term with peek at a random 25 % of the steps",
               "peek_term_tf8": "peek_term with an update every 8 steps (half the updates)",
               "peek_term_margin": "peek_term + DQfD's margin loss toward the peeked best action",
               "peek_term_n10": "peek_term with 10-step returns (3 in the default)",
               "peek_term_raster": "peek_term + a bird's-eye grid in the agent's frame, read by a CNN (raster_size 27)",
               "term_raster": "time limits as terminals + the raster branch: the raster default's plain-TD row",
               "term_raster_reward": "term_raster + the gain head on the taken action's reward (no simulator labels)",
               "peek_term_grid": "peek_term + the raster alone (point_net=False: no point network)",
               "peek_term_raster_eg50": "the raster default + half the exploratory steps take the peeked best action",
               "peek_term_grid_eg50": "the raster alone (peek_term_grid) + half the exploratory steps take the peeked best action",
               "peek_term_raster_split": "the raster default + Q split into the gain head's first reward and "
                                         "the categorical head's rest (aux_gain_split)",
               "peek_term_raster_frontier": "the raster default + the frontier in the observation (frontier=True)",
               "peek_term_raster_g90": "the raster default with gamma 0.9 (0.95 in the default)",
               "peek_term_raster_c4": "the raster default with the gain head's loss weighted 4x (aux_gain_coef 4)",
               "peek_term_margin_fade": "peek_term_margin with the margin faded out once the training evaluations "
                                        "pass greedy's 327.9 (aux_margin_fade_score)",
               "peek_term_raster_n20": "the raster default with 20-step returns (3 in the default)",
               "peek_term_raster_50k": "the raster default trained 50k env steps (40k until session 25; the new "
                                       "default deploys its weight average)",
               "peek_term_raster_50k_n1": "peek_term_raster_50k with 1-step returns (3 in the default)",
               "peek_term_raster_50k_adv": "peek_term_raster_50k with the gain head a linear readout of the "
                                           "advantage stream's hidden layer (gain_reader='advantage')",
               "peek_term_raster_50k_seen2": "peek_term_raster_50k with the gain head on lookahead-2-seen's two-step "
                                             "values and no margin (aux_gain_labels='seen2')",
               "peek_term_raster_50k_seen2_early": "peek_term_raster_50k_seen2 with DQfD's margin toward "
                                                   "lookahead-2-seen's action on the first 20 steps of each episode "
                                                   "(aux_margin_coef 1, aux_margin_until 0.2)",
               "peek_term_raster_50k_demo": "peek_term_raster_50k with DQfD's demonstrations: lookahead-2-seen plays "
                                            "the first 5000 steps, kept in the replay, the margin on them alone "
                                            "(demo_steps 5000, aux_margin_coef 1)",
               "peek_term_raster_50k_demo_td": "peek_term_raster_50k with lookahead-2-seen's episodes in the first "
                                               "5000 steps, kept in the replay, and no margin (demo_steps 5000)",
               "peek_term_raster_pose": "the raster default with the gain head reading the grid from the pose each "
                                        "action leads to (gain_reader='pose')",
               "peek_term_raster_tf2": "the raster default with an update every 2 env steps (4 in the default)",
               "peek_term_raster_40k_tf2": "the raster default trained 40k env steps with an update every 2 (17.5k updates, "
                                           "1.56x the default's)",
               "peek_term_raster_30k_tf2": "the raster default trained 30k env steps with an update every 2 (12.5k updates "
                                           "after the warm-up, the default 11.25k: about its CPU cost)",
               "peek_term_raster_lr5": "the raster default with learning rate 5e-4 (2.5e-4 in the default)",
               "peek_term_raster_50k_ef20": "peek_term_raster_50k with epsilon at 0 by 10k steps (exploration_fraction "
                                            "0.2; 0.5 in the default)",
               "peek_term_raster_50k_ef80": "peek_term_raster_50k with epsilon at 0 by 40k steps (exploration_fraction "
                                            "0.8; 0.5 in the default)",
               "peek_term_raster_seen2_margin": "the raster default with the gain head on lookahead-2-seen's two-step "
                                                "values and DQfD's margin toward its action (aux_gain_labels='seen2', "
                                                "aux_margin_coef 1)",
               "peek_term_raster_seen2_margin_fade": "peek_term_raster_seen2_margin with the margin faded out once the "
                                                     "training evaluations pass greedy's 327.9 (aux_margin_fade_score)",
               "reward": "gain head, reward labels", "nstep10_peek": "gain head (peek), n-step 10"}
SHIPPED = "peek_term_raster_50k"  # the shipped training since 7a908d8 (the raster default 1166daa-7a908d8 trained 40k)
WA = "+wa"  # a weight average's row: <variant>+wa<decay>
DEFAULT = f"{SHIPPED}{WA}0.998"  # the P(> X) column's reference: what the shipped config plays (its 0.998 average)
STEPS = (1, 2, 3, 5, 10, 20, 30, 50, 70, 100)  # the step table's columns


def cpu_seconds(path: str) -> float:
    rows = [line.split() for line in open(path) if line.strip()]
    return sum(float(u) + float(s) for u, s, *_ in rows)


def collect(root: str) -> dict:
    out = {}
    for seed_dir in sorted(glob.glob(os.path.join(root, "*", "seed*"))):
        summary = os.path.join(seed_dir, "eval", "episodes.csv")
        if not os.path.exists(summary) or not os.path.exists(os.path.join(seed_dir, "cpu.txt")):
            continue
        variant, seed = os.path.basename(os.path.dirname(seed_dir)), int(os.path.basename(seed_dir)[4:])
        (run,) = load(os.path.join(seed_dir, "eval")).values()
        curve_path = os.path.join(seed_dir, "evaluations_cpu.json")
        curve = json.load(open(curve_path)) if os.path.exists(curve_path) else []
        area_path = os.path.join(seed_dir, "area_curve.json")  # scripts/area_curve.py: snapshots played here
        area_curve = json.load(open(area_path)) if os.path.exists(area_path) else []
        averages = {}  # decay -> the weight average's play (cloud_ablation.sh's WEIGHT_AVERAGE)
        for wa in sorted(glob.glob(os.path.join(seed_dir, "eval_wa*", "episodes.csv"))):
            (averages[os.path.basename(os.path.dirname(wa))[len("eval_wa"):]],) = load(os.path.dirname(wa)).values()
        cpu_s = cpu_seconds(os.path.join(seed_dir, "cpu.txt"))
        out.setdefault(variant, {})[seed] = {**run, "cpu_s": cpu_s, "curve": curve, "area_curve": area_curve,
                                             "averages": averages}
        for decay, play in averages.items():  # each average is also a row of its own: the same training
            out.setdefault(f"{variant}{WA}{decay}", {})[seed] = {**play, "cpu_s": cpu_s, "curve": curve, "area_curve": [],
                                                                "averages": {}}
    return out


def _base(variant: str) -> str:
    return variant.split(WA)[0]


def describe(variant: str) -> str:
    if WA not in variant:
        return DESCRIPTION.get(variant, "")
    decay = variant.split(WA)[1]
    return f"{DESCRIPTION.get(_base(variant), _base(variant))}, played by its weight average (decay {decay}, callbacks.WeightAverage)"


def row_order(variant: str) -> tuple[int, str]:
    return (list(DESCRIPTION).index(_base(variant)) if _base(variant) in DESCRIPTION else 99, variant)


def _against(runs: dict, ref: str, variant: str, finals: np.ndarray, aucs: np.ndarray,
             reps: int = 2000) -> tuple[float, float] | None:
    """rliable's probability of improvement of ``variant`` over ``ref`` (step 100, area), or None."""
    other = runs.get(ref, {})
    if variant == ref or not other:
        return None
    ref_f = np.stack([other[s]["final"] for s in sorted(other)])
    ref_a = np.stack([other[s]["auc"] for s in sorted(other)])
    return (stats.probability_of_improvement(finals, ref_f, reps=reps)[0],
            stats.probability_of_improvement(aucs, ref_a, reps=reps)[0])


def cpu_to_reach(curve: list[dict], level: float) -> float | None:
    """CPU minutes at the first training evaluation whose mean reaches ``level`` (None: never)."""
    for row in curve:
        if row["mean_reward"] >= level:
            return row["cpu_seconds"] / 60
    return None


def cpu_to_area(area_curve: list[dict], level: float) -> float | str | None:
    """CPU minutes at the first snapshot whose area on the layouts reaches ``level``: None where the
    run has no snapshots played (scripts/area_curve.py), "never" where none reaches it, "?" where the
    snapshot that does has no CPU time (no training evaluation at its step)."""
    if not area_curve:
        return None
    for row in area_curve:
        if row["area"] >= level:
            return "?" if row["cpu_seconds"] is None else row["cpu_seconds"] / 60
    return "never"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", nargs="?", default="results/cloud_ablation")
    p.add_argument("--reps", type=int, default=2000, help="rliable's bootstrap repetitions (fewer: faster, wider CIs)")
    p.add_argument("--against", default=DEFAULT,
                   help=f"the variant of the P(> X) column beside base's (default: the shipped config, {DEFAULT})")
    a = p.parse_args()
    if a.reps < 1:
        p.error(f"--reps must be >= 1, got {a.reps}")
    if _base(a.against) not in SIGNALS:
        p.error(f"--against must be one of {sorted(SIGNALS)}, optionally with {WA}<decay>, got {a.against!r}")
    base = load(os.path.join(a.root, "baselines"))
    greedy, la2 = base["greedy"], base["lookahead-2"]
    runs = collect(a.root)
    report, lines = {}, [
        f"Layouts 1000-1029 (30 x 100 steps), plain play. Greedy {greedy['final'].mean():.1f} at step 100, area "
        f"{greedy['auc'].mean():.1f}; lookahead-2 {la2['final'].mean():.1f}, area {la2['auc'].mean():.1f}.",
        "",
        "| variant | signals | seeds | step 100 per seed | mean | IQM [95 % CI] | area per seed | mean area | "
        f"P(> greedy) step 100 / area | P(> base) step 100 / area | P(> {a.against}) step 100 / area | "
        "CPU min per seed | CPU min to greedy's level (training evals) | CPU min to greedy's area (snapshots) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant in sorted(runs, key=row_order):
        seeds = runs[variant]
        order = sorted(seeds)
        finals = np.stack([seeds[s]["final"] for s in order])  # (runs, layouts)
        aucs = np.stack([seeds[s]["auc"] for s in order])
        iqm = stats.iqm(finals, reps=a.reps)
        poi_f = stats.probability_of_improvement(finals, greedy["final"][None], reps=a.reps)[0]
        poi_a = stats.probability_of_improvement(aucs, greedy["auc"][None], reps=a.reps)[0]
        vs_base, vs_default = (_against(runs, ref, variant, finals, aucs, a.reps) for ref in ("base", a.against))
        cpu = [seeds[s]["cpu_s"] / 60 for s in order]
        reach = [cpu_to_reach(seeds[s]["curve"], float(greedy["final"].mean())) for s in order]
        to_area = [cpu_to_area(seeds[s]["area_curve"], float(greedy["auc"].mean())) for s in order]
        report[variant] = {"seeds": order, "final_per_seed": finals.mean(1).round(2).tolist(),
                           "auc_per_seed": aucs.mean(1).round(2).tolist(), "final_iqm": [round(v, 2) for v in iqm],
                           "p_improvement_final": round(poi_f, 3), "p_improvement_auc": round(poi_a, 3),
                           "p_improvement_over_base": None if vs_base is None else [round(v, 3) for v in vs_base],
                           f"p_improvement_over_{a.against}": None if vs_default is None else [round(v, 3) for v in vs_default],
                           "cpu_minutes": [round(c, 1) for c in cpu],
                           "cpu_minutes_to_greedy_level": [None if r is None else round(r, 1) for r in reach],
                           "cpu_minutes_to_greedy_area": [round(r, 1) if isinstance(r, float) else r for r in to_area]}
        fmt = lambda xs: ", ".join(f"{x:.1f}" for x in xs)  # noqa: E731
        lines.append(
            f"| {variant}: {describe(variant)} | {SIGNALS.get(_base(variant), '?')} | {len(order)} | "
            f"{fmt(finals.mean(1))} | {finals.mean():.1f} | {iqm[0]:.1f} [{iqm[1]:.1f}, {iqm[2]:.1f}] | "
            f"{fmt(aucs.mean(1))} | {aucs.mean():.1f} | {poi_f:.2f} / {poi_a:.2f} | "
            f"{'' if vs_base is None else f'{vs_base[0]:.2f} / {vs_base[1]:.2f}'} | "
            f"{'' if vs_default is None else f'{vs_default[0]:.2f} / {vs_default[1]:.2f}'} | {fmt(cpu)} | "
            f"{', '.join('never' if r is None else f'{r:.1f}' for r in reach)} | "
            f"{'' if all(r is None for r in to_area) else ', '.join(_minutes(r) for r in to_area)} |")
    lines += ["", step_table(runs, greedy, la2), "", average_table(runs)]
    text = "\n".join(lines) + "\n"
    print(text)
    atomic_write(os.path.join(a.root, "report.md"), lambda f: f.write(text))
    atomic_write(os.path.join(a.root, "report.json"), lambda f: json.dump(report, f, indent=1))
    plot_curves(runs, float(greedy["final"].mean()), os.path.join(a.root, "cpu_curve.png"))
    if any(seed["area_curve"] for seeds in runs.values() for seed in seeds.values()):
        plot_curves(runs, float(greedy["auc"].mean()), os.path.join(a.root, "area_curve.png"), area=True)
    if "base" in runs and SHIPPED in runs:
        plot_old_new(runs, float(greedy["final"].mean()), float(greedy["auc"].mean()),
                     os.path.join(a.root, "old_new_curve.png"))
    return 0


def step_table(runs: dict, greedy: dict, la2: dict) -> str:
    """Points at a few steps (the mean over seeds and layouts), each with its difference from
    greedy's: where a variant's area is won or lost."""
    head = " | ".join(f"step {t}" for t in STEPS)
    rows = ["Points at step t (the mean over seeds and layouts; in brackets, minus greedy's).", "",
            f"| variant | seeds | {head} |", "|---|---|" + "---|" * len(STEPS)]
    g = greedy["points"].mean(0)
    for name, pts in (("greedy", greedy["points"]), ("lookahead-2", la2["points"])):
        rows.append(f"| {name} | | " + " | ".join(f"{pts.mean(0)[t]:.1f}" for t in STEPS) + " |")
    for variant in sorted(runs, key=row_order):
        m = np.mean([runs[variant][s]["points"].mean(0) for s in runs[variant]], axis=0)
        rows.append(f"| {variant} | {len(runs[variant])} | " + " | ".join(f"{m[t]:.1f} ({m[t] - g[t]:+.1f})" for t in STEPS)
                    + " |")
    return "\n".join(rows)


def average_table(runs: dict) -> str:
    """Each run with weight averages: the final model's step 100 / area beside each average's, and
    the mean difference over those runs (paired: the same run, the same layouts)."""
    decays = sorted({d for seeds in runs.values() for r in seeds.values() for d in r["averages"]}, key=float)
    if not decays:
        return ""
    rows = ["The weight averages (callbacks.WeightAverage) beside each run's final model, step 100 / area on the "
            "same layouts.", "", "| run | final model | " + " | ".join(f"average, decay {d}" for d in decays) + " |",
            "|---|---|" + "---|" * len(decays)]
    diffs = {d: [] for d in decays}
    for variant in sorted(runs):
        for seed, r in sorted(runs[variant].items()):
            if not r["averages"]:
                continue
            cells = []
            for d in decays:
                a = r["averages"].get(d)
                if a is None:
                    cells.append("")
                    continue
                diffs[d].append((a["final"].mean() - r["final"].mean(), a["auc"].mean() - r["auc"].mean()))
                cells.append(f"{a['final'].mean():.1f} / {a['auc'].mean():.1f}")
            rows.append(f"| {variant} seed {seed} | {r['final'].mean():.1f} / {r['auc'].mean():.1f} | " + " | ".join(cells)
                        + " |")
    rows.append("| mean difference (average - final) | | " + " | ".join(
        f"{np.mean([x for x, _ in diffs[d]]):+.1f} / {np.mean([y for _, y in diffs[d]]):+.1f} over {len(diffs[d])}"
        for d in decays) + " |")
    return "\n".join(rows)


def seed_band(curves: list[list[dict]], key: str) -> dict[str, np.ndarray]:
    """The mean over seeds of ``key`` at each env step that every seed's curve has (with a CPU time),
    with the seeds' minimum and maximum and their mean CPU minutes there. ``curves``: one list of rows
    (``timesteps``, ``cpu_seconds``, ``key``) per seed; seeds without rows are left out."""
    curves = [[r for r in c if r.get("cpu_seconds") is not None] for c in curves]
    curves = [c for c in curves if c]
    if not curves:
        return {name: np.zeros(0) for name in ("steps", "cpu_minutes", "mean", "low", "high")}
    steps = sorted(set.intersection(*({r["timesteps"] for r in c} for c in curves)))
    at = [{r["timesteps"]: r for r in c} for c in curves]
    values = np.array([[seed[n][key] for n in steps] for seed in at], dtype=float).reshape(len(at), len(steps))
    cpu = np.array([[seed[n]["cpu_seconds"] / 60 for n in steps] for seed in at], dtype=float).reshape(len(at), len(steps))
    return {"steps": np.array(steps), "cpu_minutes": cpu.mean(0), "mean": values.mean(0),
            "low": values.min(0), "high": values.max(0)}


# The old-beside-new figure's lines: the old default, the 40k default before it, the shipped one, and the gain
# head on rewards alone; the shipped average (DEFAULT) is a point of its own at the end (it has no snapshots).
OLD_NEW = {"base": ("old default", "#555555"), "base_rerun": ("old default, rerun", "#aaaaaa"),
           "peek_term_raster": ("the 40k default, 1166daa-7a908d8", "#ff9896"),
           SHIPPED: ("shipped, its trained weights", "#d62728"),
           "term_raster_reward": ("no simulator labels", "#1f77b4")}


def plot_old_new(runs: dict, greedy_final: float, greedy_auc: float, path: str) -> None:
    """The issue's figure: the old default beside the new over their seeds (and the variants of ``OLD_NEW``
    that have runs), against training CPU minutes.
    Left: the training runs' own evaluations (5 episodes, points at the last step); right: the area
    of the snapshots played on layouts 1000-1029. A line is the mean over the seeds that have that
    step, the band their range; each panel's title says how many seeds it has of each."""
    from sb3_pointcloud.plots import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.2), dpi=110)
    panels = ((axes[0], "curve", "mean_reward", greedy_final, "masked evaluation during training (5 episodes)"),
              (axes[1], "area_curve", "area", greedy_auc, "area, snapshots on layouts 1000-1029"))
    for ax, field, key, level, ylabel in panels:
        counts = []
        for variant, (role, colour) in OLD_NEW.items():
            if variant not in runs:
                continue
            band = seed_band([runs[variant][s][field] for s in sorted(runs[variant])], key)
            if not len(band["steps"]):
                continue
            counts.append(f"{variant} {sum(1 for s in runs[variant].values() if s[field])}")
            ax.plot(band["cpu_minutes"], band["mean"], color=colour, marker=".",
                    label=f"{variant}: {role} ({SIGNALS.get(_base(variant), '?')})")
            ax.fill_between(band["cpu_minutes"], band["low"], band["high"], color=colour, alpha=0.2)
        if field == "area_curve" and runs.get(DEFAULT):  # the deployed average: the mean over its seeds, at the end
            seeds = runs[DEFAULT].values()
            ax.plot([np.mean([s["cpu_s"] for s in seeds]) / 60], [np.mean([s["auc"].mean() for s in seeds])],
                    marker="*", markersize=12, color=OLD_NEW[SHIPPED][1], linestyle="none",
                    label=f"{DEFAULT}: shipped, played by its weight average ({len(seeds)} seeds)")
        ax.axhline(level, color="black", linestyle="--", linewidth=1, label="greedy (layouts 1000-1029)")
        ax.set_xlabel("training CPU minutes (user + system)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.set_title(textwrap.fill("seeds: " + ", ".join(counts), 70), fontsize=8)
    legend = {}  # one legend for both panels, below them
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=2, fontsize=7)
    fig.suptitle("the old default (plain TD), the 40k default, the shipped one and the gain head on rewards alone: "
                 "mean over seeds, band = their range", fontsize=10)
    fig.tight_layout(rect=(0, 0.17, 1, 1))
    fig.savefig(path)
    plt.close(fig)


def _minutes(r) -> str:
    if r is None:
        return "not played"
    return f"{r:.1f}" if isinstance(r, float) else r


def plot_curves(runs: dict, greedy_level: float, path: str, area: bool = False) -> None:
    """Score against training CPU minutes, a line per run: the 5-episode training evaluations'
    final points, or (``area``) the area under the curve of the snapshots played on the layouts."""
    from sb3_pointcloud.plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4), dpi=110)
    colours = {"base": "#555555", "term": "#8c564b", "peek": "#1f77b4", "peek_term": "#d62728", "reward": "#2ca02c",
               "peek_term_f25": "#ff7f0e", "peek_term_main": "#9467bd", "peek_term_tf8": "#17becf",
               "peek_term_margin": "#e377c2", "peek_term_n10": "#8c564b", "peek_term_raster": "#bcbd22",
               "term_raster": "#7f7f7f", "peek_term_grid": "#000080",
               "peek_term_raster_eg50": "#2ca02c", "peek_term_grid_eg50": "#98df8a",
               "peek_term_raster_split": "#ff9896", "peek_term_raster_frontier": "#1f77b4",
               "peek_term_raster_g90": "#d62728", "peek_term_raster_c4": "#9467bd",
               "term_raster_reward": "#8c564b", "peek_term_margin_fade": "#f7b6d2",
               "peek_term_raster_n20": "#17becf", "peek_term_raster_50k": "#ff7f0e", "peek_term_raster_50k_n1": "#bcbd22",
               "peek_term_raster_pose": "#2ca02c", "peek_term_raster_tf2": "#e377c2",
               "peek_term_raster_lr5": "#8c564b", "peek_term_raster_seen2_margin": "#d62728",
               "peek_term_raster_seen2_margin_fade": "#ff9896"}
    for variant, seeds in runs.items():
        if WA in variant:  # the same training as its variant's line
            continue
        for k, s in enumerate(sorted(seeds)):
            if area:
                c = [r for r in seeds[s]["area_curve"] if r["cpu_seconds"] is not None]
                xs, ys = [r["cpu_seconds"] / 60 for r in c], [r["area"] for r in c]
            else:
                c = seeds[s]["curve"]
                xs, ys = [r["cpu_seconds"] / 60 for r in c], [r["mean_reward"] for r in c]
            if c:
                ax.plot(xs, ys, color=colours.get(variant), alpha=0.8, label=variant if k == 0 else None, marker=".")
    ax.axhline(greedy_level, color="black", linestyle="--", linewidth=1, label="greedy (layouts 1000-1029)")
    ax.set_xlabel("training CPU minutes (user + system)")
    ax.set_ylabel("area, snapshots on layouts 1000-1029" if area
                  else "masked evaluation during training (5 episodes)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
