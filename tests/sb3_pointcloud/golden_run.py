"""A fixed-seed short training of the shipped default, recorded: the loss of every update and
every action taken. ``test_golden.py`` compares the current code with the record made by an
older commit, so a change that claims to change nothing (a faster path) is checked against
what the code did before it.

    python tests/sb3_pointcloud/golden_run.py --out tests/sb3_pointcloud/data/golden_default.json
    python tests/sb3_pointcloud/golden_run.py --plain-td --out tests/sb3_pointcloud/data/golden_plain_td.json
(run from the commit that is the reference; see the test for which one made each file).
``--plain-td`` turns the default's switches past plain TD off (the gain head, time-limit
terminals and the raster branch), which gives the default as it was before issue 23;
``--no-raster`` turns off only the raster branch.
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
from sb3_pointcloud.zoo import config_kwargs

STEPS, LEARNING_STARTS, SEED = 240, 80, 3


def record(steps: int = STEPS, plain_td: bool = False, raster: bool = True, kept_neighbours: bool = True) -> dict:
    """The run; ``kept_neighbours=False`` has every update find its batch's neighbours itself
    instead of reading those the replay buffer kept (the same numbers, by the test)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)  # the float order of a reduction depends on the thread count
    try:
        conf = yaml.safe_load(open(resources.files("sb3_pointcloud") / "zoo_configs" / "rainbow.yml"))["SearchCoverage-v0"]
        env = DummyVecEnv([lambda: CollisionFreeWrapper(gym.make("SearchCoverage-v0", **conf["env_kwargs"]))])
        skip = {"policy", "n_timesteps", "env_kwargs", "env_wrapper", "callback", "policy_kwargs", "replay_buffer_kwargs"}
        kw = {k: v for k, v in conf.items() if k not in skip}
        kw.update(learning_starts=LEARNING_STARTS, seed=SEED, exploration_fraction=0.02, target_update_interval=40,
                  policy_kwargs=config_kwargs(conf, "policy_kwargs"),
                  replay_buffer_kwargs=config_kwargs(conf, "replay_buffer_kwargs"))
        if plain_td or not raster:  # the extractor as it was before the raster branch
            kw["policy_kwargs"]["features_extractor_kwargs"].pop("raster_size", None)
        if plain_td:
            kw["aux_gain_coef"] = 0.0
            kw["replay_buffer_kwargs"].pop("handle_timeout_termination", None)
        model = Rainbow(conf["policy"], env, **kw)
        if not kept_neighbours:
            model.replay_buffer.set_neighbour_fn(None)
        losses, actions = [], []
        losses_of = model._losses

        def recorded_losses(data):
            per_sample, extras = losses_of(data)
            total = (data.weights.view(-1) * per_sample.detach()).mean() + sum(e.detach() for e in extras.values())
            losses.append(float(total))
            return per_sample, extras

        model._losses = recorded_losses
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
    p.add_argument("--plain-td", action="store_true", help="the gain head, time-limit terminals and raster off")
    p.add_argument("--no-raster", action="store_true", help="the raster branch off (the default of 5b8fa7e)")
    args = p.parse_args()
    res = record(plain_td=args.plain_td, raster=not args.no_raster)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(res, f)
    os.replace(tmp, args.out)
    print(f"{len(res['losses'])} updates, {len(res['actions'])} actions -> {args.out}")


if __name__ == "__main__":
    main()
