"""Do a study's final models of different archs act alike? For one training seed, play one arch's
model (masked, deterministic) on protocol layouts and, at every observation, ask each arch's
final model for its masked greedy action: the share of steps where it picks the same action,
and how often each model picks each action.

    python scripts/action_agreement.py --study-dir results/arch_study --seed 0 --lead Cs256s128h1

Near-identical masked evaluations across archs (the same 3-episode returns at the same step)
and one dominant action would say the nets have learned an action preference more than a
reading of the cloud.
"""
import argparse
import collections
import glob
import json
import os

import gymnasium as gym
import torch as th

import search_coverage_envs  # noqa: F401  (registers the ids)
from sb3_pointcloud.evaluation import load_model
from sb3_pointcloud.model_files import model_env_options
from search_coverage_envs.search_coverage import ACTION_NAMES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--study-dir", default="results/arch_study")
    p.add_argument("--seed", type=int, default=0, help="the training seed whose models are compared")
    p.add_argument("--lead", default=None, help="the arch whose actions are played (default: the first)")
    p.add_argument("--layouts", type=int, default=3, help="protocol layouts reset(seed=0..N-1)")
    p.add_argument("--steps", type=int, default=100)
    args = p.parse_args()
    th.set_num_threads(1)
    pattern = os.path.join(args.study_dir, "runs", f"arch=*,seed={args.seed}", "result.json")
    paths = {}
    for path in sorted(glob.glob(pattern)):
        with open(path) as f:
            result = json.load(f)
        paths[result["params"]["arch"]] = os.path.join(args.study_dir, result["model"])  # relative to the study dir
    if not paths:
        raise SystemExit(f"no finished runs for seed {args.seed} under {args.study_dir!r}")
    lead = args.lead or next(iter(paths))
    if lead not in paths:
        raise SystemExit(f"--lead {lead!r}: no finished run for seed {args.seed}; have {sorted(paths)}")
    models = {a: load_model(p) for a, p in paths.items()}
    env = gym.make("SearchCoverage-v0", max_episode_steps=args.steps, **model_env_options(paths[lead], args.steps))
    same = collections.Counter()
    counts = {a: collections.Counter() for a in models}
    n = 0
    for layout in range(args.layouts):
        obs, info = env.reset(seed=layout)
        for _ in range(args.steps):
            acts = {a: int(m.predict(obs, deterministic=True, action_masks=info["action_mask"])[0])
                    for a, m in models.items()}
            for a, act in acts.items():
                counts[a][ACTION_NAMES[act]] += 1
                same[a] += act == acts[lead]
            n += 1
            obs, _, term, trunc, info = env.step(acts[lead])
            if term or trunc:
                break
    print(f"seed {args.seed}: {lead}'s actions played on layouts 0-{args.layouts - 1}, {n} steps")
    for a in models:
        top = ", ".join(f"{k} {v / n:.2f}" for k, v in counts[a].most_common(3))
        print(f"  {a:14s} same action as {lead}: {same[a] / n:.2f}   most chosen: {top}")


if __name__ == "__main__":
    main()
