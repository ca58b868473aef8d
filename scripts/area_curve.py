"""Play a training run's snapshots on the ablation's layouts: the area under the curve against CPU minutes.

    python scripts/area_curve.py logs/cloud_ablation/peek_term_raster/seed0 \
        results/cloud_ablation/peek_term_raster/seed0 [--seed 1000 --episodes 30 --steps 100]

Reads the snapshots of one run (the zoo's ``--save-freq`` files ``rl_model_<N>_steps.zip``, or
``snapshots/model_<N>.zip``) under RUN, plays each plainly (masked, deterministic) on layouts
``reset(seed=SEED ...)``, and writes ``OUT/area_curve.json``: one row per snapshot with its env
steps, the mean points at the last step, the area under the curve (the mean over steps of the points so far, as
``evaluate``'s ``auc``) and the training process's CPU seconds at the training evaluation of the
same step (``OUT/evaluations_cpu.json``, as cloud_ablation.sh copies it; ``null`` where that step
has none). Resumable: snapshots already in the file are not played again; the file is rewritten
atomically after each one. ``scripts/cloud_report.py`` reads it for the CPU minutes to greedy's area.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re

from tqdm.auto import tqdm

from sb3_pointcloud.cli import agent_env_kwargs
from sb3_pointcloud.evaluation import load_agent, run_agent, summarize
from sb3_pointcloud.experiment import make_env
from sb3_pointcloud.io import atomic_write


def snapshot_steps(path: str) -> int | None:
    """The env steps of a snapshot file (the zoo's ``rl_model_<N>_steps.zip``, or
    ``snapshots/model_<N>.zip``), None for any other file."""
    name, folder = os.path.basename(path), os.path.basename(os.path.dirname(path))
    m = re.fullmatch(r"rl_model_(\d+)_steps\.zip", name) or (folder == "snapshots" and re.fullmatch(r"model_(\d+)\.zip", name))
    return int(m.group(1)) if m else None


def snapshots(run: str) -> dict[int, str]:
    """{env steps: path} of every snapshot under ``run`` (the newest path where a step repeats)."""
    found = {}
    for path in sorted(glob.glob(os.path.join(run, "**", "*.zip"), recursive=True), key=os.path.getmtime):
        steps = snapshot_steps(path)
        if steps is not None:
            found[steps] = path
    return dict(sorted(found.items()))


def cpu_at(out: str) -> dict[int, float]:
    path = os.path.join(out, "evaluations_cpu.json")
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return {int(r["timesteps"]): float(r["cpu_seconds"]) for r in json.load(f)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="the run's log folder (cloud_ablation.sh: logs/cloud_ablation/<variant>/seed<S>)")
    p.add_argument("out", help="its results folder, where area_curve.json goes")
    p.add_argument("--env", default="SearchCoverage-v0")
    p.add_argument("--seed", type=int, default=1000, help="the first layout (1000: not the protocol's 0-99)")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args()
    if not os.path.isdir(args.run):
        raise SystemExit(f"run {args.run!r} is not a folder")
    found = snapshots(args.run)
    if not found:
        raise SystemExit(f"no snapshots (rl_model_<N>_steps.zip or snapshots/model_<N>.zip) under {args.run!r}")
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "area_curve.json")
    rows = []
    if os.path.exists(path):
        with open(path) as f:
            rows = json.load(f)
        if any((r["layouts_seed"], r["episodes"], r["steps"]) != (args.seed, args.episodes, args.steps) for r in rows):
            raise SystemExit(f"{path} was played on other layouts or episodes; remove it to start again")
    cpu = cpu_at(args.out)
    for r in rows:  # the training's evaluations may have been copied since
        r["cpu_seconds"] = cpu.get(r["timesteps"], r["cpu_seconds"])
    done = {r["timesteps"] for r in rows}
    todo = [(n, f) for n, f in found.items() if n not in done]
    for n, file in tqdm(todo, unit="snapshot", disable=args.no_progress):
        env = make_env(args.env, agent_env_kwargs(file, {}, args.steps), args.steps)
        agent = load_agent(file, env, seed=args.seed)
        s = summarize(run_agent(agent, env, args.episodes, args.steps, seed=args.seed))
        rows.append({"timesteps": n, "cpu_seconds": cpu.get(n), "final_points": s["final_points"]["mean"],
                     "area": s["auc"]["mean"], "layouts_seed": args.seed, "episodes": args.episodes, "steps": args.steps,
                     "snapshot": os.path.relpath(file, args.run)})
        rows.sort(key=lambda r: r["timesteps"])
        atomic_write(path, lambda f: json.dump(rows, f, indent=1))
    for r in rows:
        print(f"{r['timesteps']:>7d} env steps  CPU s {r['cpu_seconds']}  points at step {r['steps']} "
              f"{r['final_points']:.1f}  area {r['area']:.1f}")


if __name__ == "__main__":
    main()
