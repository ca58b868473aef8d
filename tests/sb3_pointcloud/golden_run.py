"""A fixed-seed short training of the shipped default, recorded: the loss of every update and
every action taken. ``test_golden.py`` compares the current code with the record made by an
older commit, so a change that claims to change nothing (a faster path) is checked against
what the code did before it.

    python tests/sb3_pointcloud/golden_run.py --out tests/sb3_pointcloud/data/golden_default.json
(run from the commit that is the reference; see the test for which one made the file)
"""

from __future__ import annotations

import argparse
import json
import os
from importlib import resources

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.vec_env import DummyVecEnv

import search_coverage_envs  # noqa: F401
from sb3_pointcloud import CollisionFreeWrapper, Rainbow

STEPS, LEARNING_STARTS, SEED = 240, 80, 3


def record(steps: int = STEPS) -> dict:
    threads = th.get_num_threads()
    th.set_num_threads(1)  # the float order of a reduction depends on the thread count
    try:
        conf = yaml.safe_load(open(resources.files("sb3_pointcloud") / "zoo_configs" / "rainbow.yml"))["SearchCoverage-v0"]
        env = DummyVecEnv([lambda: CollisionFreeWrapper(gym.make("SearchCoverage-v0", **conf["env_kwargs"]))])
        skip = {"policy", "n_timesteps", "env_kwargs", "env_wrapper", "callback", "policy_kwargs", "replay_buffer_kwargs"}
        kw = {k: v for k, v in conf.items() if k not in skip}
        kw.update(learning_starts=LEARNING_STARTS, seed=SEED, exploration_fraction=0.02, target_update_interval=40,
                  policy_kwargs=eval(conf["policy_kwargs"], {"dict": dict}),  # noqa: S307 - our YAML
                  replay_buffer_kwargs=eval(conf["replay_buffer_kwargs"], {"dict": dict}))  # noqa: S307
        model = Rainbow(conf["policy"], env, **kw)
        losses, actions = [], []
        per_sample = model._per_sample_loss

        def recorded_loss(data):
            out = per_sample(data)
            losses.append(float((data.weights.view(-1) * out.detach()).mean()))
            return out

        model._per_sample_loss = recorded_loss
        step = env.step

        def recorded_step(a):
            actions.append(int(np.asarray(a).ravel()[0]))
            return step(a)

        env.step = recorded_step
        model.learn(steps)
        return {"losses": losses, "actions": actions, "steps": steps, "torch": th.__version__}
    finally:
        th.set_num_threads(threads)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    args = p.parse_args()
    res = record()
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(res, f)
    os.replace(tmp, args.out)
    print(f"{len(res['losses'])} updates, {len(res['actions'])} actions -> {args.out}")


if __name__ == "__main__":
    main()
