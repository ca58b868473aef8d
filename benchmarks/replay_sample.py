"""Replay sampling speed: ``PointCloudReplayBuffer.sample(32)`` with PER and 3-step returns.

A buffer of the default env's observations (real ones, from a random walk) is filled, then
batches are drawn and priorities updated, as ``train()`` does. Prints samples/s (median of
``--repeats``).

    python benchmarks/replay_sample.py [--json out.json]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from _report import emit

from sb3_pointcloud.buffers import PointCloudReplayBuffer
from search_coverage_envs.search_coverage import SearchCoverageEnv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fill", type=int, default=2000)
    p.add_argument("--batches", type=int, default=200)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    env = SearchCoverageEnv(sensor_resolution=(160, 96), max_episode_steps=100)
    rng = np.random.default_rng(0)
    buf = PointCloudReplayBuffer(args.fill, env.observation_space, env.action_space, device="cpu", n_steps=3,
                                 prioritized=True, gamma=0.95)
    obs, info = env.reset(seed=0)
    for _ in range(args.fill):
        a = int(rng.choice(np.flatnonzero(env.action_masks())))
        nxt, r, term, trunc, info = env.step(a)
        buf.add(obs[None], nxt[None], np.array([a]), np.array([r]), np.array([term or trunc]),
                [{**info, "TimeLimit.truncated": trunc}])
        obs = nxt
        if term or trunc:
            obs, info = env.reset()
    np.random.seed(0)
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for _ in range(args.batches):
            s = buf.sample(32)
            buf.update_priorities(s.indices, np.random.random(len(s.indices)))
        rates.append(args.batches / (time.perf_counter() - t0))
    res = {"batch": 32, "fill": args.fill, "samples_per_s_median": round(statistics.median(rates), 1)}
    emit(res, args.json)


if __name__ == "__main__":
    main()
