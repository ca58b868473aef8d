"""How agents play the first steps: issue 23's reading-the-cloud measurements (the module
``sb3_pointcloud.diagnostics`` says what each figure is). Plays each agent masked and
deterministic on layouts reset(seed=SEED..SEED+EPISODES-1), episodes of --horizon steps (the
model's time feature counts down over them), the first --steps of them measured.

    python scripts/early_play.py --agents logs/main_seeds/seed0.zip greedy --seed 1000 \
        --episodes 20 --steps 30 --out results/early_play/main.json
"""
import argparse
import json
import os

import numpy as np
import torch as th

from sb3_pointcloud.cli import agent_env_kwargs
from sb3_pointcloud.diagnostics import model_gain_predictions, model_q_values, play_with_gains, reading_stats
from sb3_pointcloud.evaluation import agent_labels, load_agent
from sb3_pointcloud.experiment import make_env
from sb3_pointcloud.io import atomic_write
from search_coverage_envs.contract import ACTION_NAMES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", nargs="+", required=True, help="model .zip files and/or baseline names")
    p.add_argument("--env", default="SearchCoverage-v0")
    p.add_argument("--seed", type=int, default=1000, help="the first layout (not the protocol's 0-99)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--steps", type=int, default=30, help="the first steps measured")
    p.add_argument("--horizon", type=int, default=100, help="the episode length the agent plays under")
    p.add_argument("--out", default=None, help="a .json file for the figures")
    args = p.parse_args()
    if not 1 <= args.steps <= args.horizon:
        raise SystemExit(f"--steps must be in [1, --horizon={args.horizon}], got {args.steps}")
    th.set_num_threads(1)
    rows = {}
    for spec, label in zip(args.agents, agent_labels(args.agents)):
        env = make_env(args.env, agent_env_kwargs(spec, {}, args.horizon), args.horizon)
        try:
            agent = load_agent(spec, env, seed=args.seed)
        except ValueError as err:
            raise SystemExit(f"--agents {spec!r}: {err}") from None
        print(f"{label}: {args.episodes} layouts x {args.steps} steps", flush=True)
        record = play_with_gains(agent, env, args.episodes, args.steps, args.seed, q_values=model_q_values(agent),
                                 head_gains=model_gain_predictions(agent))
        rows[label] = {"spec": spec, **reading_stats(record, ACTION_NAMES)}
    print(f"first {args.steps} steps, layouts {args.seed}-{args.seed + args.episodes - 1}")
    print("| agent | picks a most-gaining action | points lost / on offer per step | Q-gain correlation "
          "| most common first action | right's share | gain head: most-gaining / correlation |")
    print("|---|---|---|---|---|---|---|")
    for label, r in rows.items():
        first = max(r["first_action"], key=r["first_action"].get)
        corr = "" if np.isnan(r["q_gain_corr"]) else f"{r['q_gain_corr']:.2f}"
        head = f"{100 * r['head_best_share']:.1f} % / {r['head_gain_corr']:.2f}" if "head_best_share" in r else ""
        print(f"| {label} | {100 * r['best_share']:.1f} % | {r['lost_per_step']:.1f} / {r['offered_per_step']:.1f} "
              f"| {corr} | {first} ({r['first_action'][first]} of {args.episodes}) "
              f"| {100 * r['action_share']['right']:.1f} % | {head} |")
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        meta = {k: getattr(args, k) for k in ("env", "seed", "episodes", "steps", "horizon")}
        atomic_write(args.out, lambda f: json.dump({"meta": meta, "agents": rows}, f, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
