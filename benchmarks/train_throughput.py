"""Env steps per second of the default training pipeline, and where the time goes.

Builds the shipped default (``zoo_configs/rainbow.yml``, section ``SearchCoverage-v0``: the
CPU preset, C51, PER, 3-step returns, masks, the env options) directly from the YAML, fills
``--warmup`` steps, then times ``--steps`` env steps of ``learn()`` (training every
``train_freq`` steps, as configured) and splits them:

- acting: ``_sample_action`` without the masks (the greedy forward, any masked re-argmax);
- masks: reading the envs' action masks;
- env: ``VecEnv.step``;
- add: ``replay_buffer.add`` (the codec's encode);
- sample: ``replay_buffer.sample`` (sum tree, decode, n-step);
- update: the rest of ``train()`` (forwards, backward, optimizer);
- priorities: ``replay_buffer.update_priorities``;
- other: callbacks, logging, SB3's loop.

    python benchmarks/train_throughput.py --repeats 3 [--set aux_gain_coef=0] [--json out.json]

``--n-envs N`` steps N envs in one DummyVecEnv and acts for all of them with one batched
forward (masks per env); ``train_freq`` is divided by N, so that the updates per env step, and
the samples each one learns from, stay the config's. The timed ``--steps`` are env steps.
"""

from __future__ import annotations

import argparse
import ast
import statistics
import time
from collections import defaultdict
from importlib import resources

import gymnasium as gym
import torch as th
import yaml
from _report import emit
from stable_baselines3.common.vec_env import DummyVecEnv

import search_coverage_envs  # noqa: F401
from sb3_pointcloud import CollisionFreeWrapper, Rainbow
from sb3_pointcloud.zoo import config_kwargs


def _timed(obj, name: str, bucket: str, acc: dict) -> None:
    fn = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[bucket] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def default_config() -> dict:
    """The shipped default's section of ``zoo_configs/rainbow.yml``."""
    return yaml.safe_load(open(resources.files("sb3_pointcloud") / "zoo_configs" / "rainbow.yml"))["SearchCoverage-v0"]


RECIPE_KEYS = ("batch_size", "double_q", "train_freq", "gradient_steps", "target_update_interval")


def section_overrides(conf: dict) -> dict:
    """What ``build`` (the default's section) must change to build the section ``conf`` (a
    preset's): its network and the update recipe it sets."""
    return {**{k: conf[k] for k in RECIPE_KEYS if k in conf}, "policy_kwargs": config_kwargs(conf, "policy_kwargs")}


def build(seed: int, learning_starts: int, overrides: dict | None = None, n_envs: int = 1):
    conf = default_config()
    env_kwargs = conf.get("env_kwargs", {})
    env = DummyVecEnv([lambda: CollisionFreeWrapper(gym.make("SearchCoverage-v0", **env_kwargs))] * n_envs)
    skip = {"policy", "n_timesteps", "env_kwargs", "env_wrapper", "callback", "policy_kwargs", "replay_buffer_kwargs"}
    kw = {k: v for k, v in conf.items() if k not in skip}
    if n_envs > 1:  # SB3 counts train_freq in steps of the VecEnv: n_envs env steps each
        kw["train_freq"] = train_freq_per_vec_step(int(kw.get("train_freq", 4)), n_envs)
    kw.update(learning_starts=learning_starts, seed=seed,
              policy_kwargs=config_kwargs(conf, "policy_kwargs"),
              replay_buffer_kwargs=config_kwargs(conf, "replay_buffer_kwargs"))
    kw.update(overrides or {})
    # The static views of every pose are cast once per process (about 15 s); a long run pays that
    # once, so warm them here rather than time it. (A benchmark may reach into the env.)
    base = env.envs[0].unwrapped
    base.reset(seed=seed)
    nx, ny = base.grid_shape
    for x in range(nx):
        for y in range(ny):
            if not base.static.walls[x, y]:
                for h in range(4):
                    base.view._static_view((x, y, h))
    return Rainbow(conf["policy"], env, **kw)


def train_freq_per_vec_step(train_freq: int, n_envs: int) -> int:
    """The VecEnv steps between updates that keep ``train_freq`` env steps between them."""
    if train_freq % n_envs:
        raise SystemExit(f"--n-envs {n_envs} must divide the config's train_freq ({train_freq}), so that the "
                         "updates per env step stay the same")
    return train_freq // n_envs


def run(args) -> dict:
    model = build(args.seed, args.warmup, dict(args.set or []), args.n_envs)
    model.learn(args.warmup + 1)  # fill, past learning_starts, and compile nothing
    acc: dict[str, float] = defaultdict(float)
    inner: dict[str, float] = defaultdict(float)
    buf = model.replay_buffer
    _timed(model, "_env_masks", "masks", inner)
    _timed(model, "_sample_action", "acting+masks", acc)
    _timed(model.env, "step", "env", acc)
    _timed(buf, "add", "add", acc)
    _timed(buf, "sample", "sample", inner)
    _timed(buf, "update_priorities", "priorities", inner)
    _timed(model, "train", "train", acc)
    t0 = time.perf_counter()
    model.learn(args.steps, reset_num_timesteps=False)
    total = time.perf_counter() - t0
    parts = {
        "acting": acc["acting+masks"] - inner["masks"],
        "masks": inner["masks"],
        "env": acc["env"],
        "add": acc["add"],
        "sample": inner["sample"],
        "update": acc["train"] - inner["sample"] - inner["priorities"],
        "priorities": inner["priorities"],
    }
    parts["other"] = total - sum(parts.values())
    return {"env_steps_per_s": args.steps / total, **{f"ms_per_step/{k}": 1e3 * v / args.steps for k, v in parts.items()}}


def _assignment(text: str) -> tuple[str, object]:
    name, sep, value = text.partition("=")
    if not sep or not name.isidentifier():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a Python literal") from None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000, help="timed env steps after the warm-up")
    p.add_argument("--warmup", type=int, default=1000, help="steps before timing (learning starts there)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=1,
                   help="envs stepped together, one batched forward to act (train_freq is divided by it)")
    p.add_argument("--set", action="append", type=_assignment, metavar="NAME=VALUE",
                   help="override one of the config's algorithm arguments (a Python literal), e.g. "
                        "aux_gain_coef=0 (repeatable)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.n_envs < 1:
        p.error(f"--n-envs must be >= 1, got {args.n_envs}")
    if args.threads:
        th.set_num_threads(args.threads)
    runs = [run(args) for _ in range(args.repeats)]
    res = {k: round(statistics.median(r[k] for r in runs), 3) for k in runs[0]}
    res.update(threads=th.get_num_threads(), steps=args.steps, repeats=args.repeats, n_envs=args.n_envs)
    emit(res, args.json)


if __name__ == "__main__":
    main()
