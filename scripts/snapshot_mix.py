"""Play a mix of one run's saved models on the ablation's layouts: their weights averaged into one
network, or their Q-values averaged at each step (an ensemble), plain play (masked, deterministic).

    python scripts/snapshot_mix.py --mode weights RUN/rl_model_30000_steps.zip RUN/SearchCoverage-v0.zip \
        --out results/snapshot_mix/lr5_seed0_weights.json [--seed 1000 --episodes 30 --steps 100]

``weights``: the mean of the models' parameters (the first model's buffers), one network, as
``callbacks.WeightAverage`` gives during training but over saved snapshots. ``q``: each step's
expected Q-values are the mean of the models' (one forward per model), the masked argmax of
that. The models must be of one architecture (snapshots of one run). Writes OUT (JSON: the files,
the mean points at the last step, the area under the curve as ``evaluate``'s ``auc``), atomically.
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np
import torch as th

from sb3_pointcloud.cli import agent_env_kwargs
from sb3_pointcloud.evaluation import load_model, run_agent, summarize
from sb3_pointcloud.experiment import make_env
from sb3_pointcloud.io import atomic_write


def mix(files: list[str], mode: str):
    """One model that plays the mix of ``files`` (see the module's docstring)."""
    models = [load_model(f) for f in files]
    base = models[0]
    names = [set(m.policy.state_dict()) for m in models]
    if any(n != names[0] for n in names):
        raise ValueError(f"the models {files} are not of one architecture (their parameters differ)")
    if mode == "weights":
        params = [dict(m.policy.named_parameters()) for m in models]
        averaged = {k: th.stack([p[k].detach() for p in params]).mean(0) for k in params[0]}
        base.policy.load_state_dict({**base.policy.state_dict(), **averaged})
    elif mode == "q":
        own = [m._q_numpy for m in models]  # each model's Q-values (B, A) for acting
        base._q_numpy = lambda obs: np.mean([q(obs) for q in own], axis=0)
    else:
        raise ValueError(f"mode must be 'weights' or 'q', got {mode!r}")
    return base


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("models", nargs="+", help="two or more .zip files of one run (snapshots, the final model)")
    p.add_argument("--mode", choices=["weights", "q"], required=True)
    p.add_argument("--out", required=True, help="the JSON file to write")
    p.add_argument("--env", default="SearchCoverage-v0")
    p.add_argument("--seed", type=int, default=1000, help="the first layout (1000: not the protocol's 0-99)")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--steps", type=int, default=100)
    a = p.parse_args()
    if len(a.models) < 2:
        p.error(f"a mix needs two or more models, got {len(a.models)}")
    th.set_num_threads(1)
    agent = mix(a.models, a.mode)
    env = make_env(a.env, agent_env_kwargs(a.models[0], {}, a.steps), a.steps)
    s = summarize(run_agent(agent, env, a.episodes, a.steps, seed=a.seed))
    row = {"mode": a.mode, "models": a.models, "final_points": s["final_points"]["mean"], "area": s["auc"]["mean"],
           "layouts_seed": a.seed, "episodes": a.episodes, "steps": a.steps}
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    atomic_write(a.out, lambda f: json.dump(row, f, indent=1))
    print(f"{a.mode} mix of {len(a.models)}: points at step {a.steps} {row['final_points']:.1f}, area {row['area']:.1f}")


if __name__ == "__main__":
    main()
