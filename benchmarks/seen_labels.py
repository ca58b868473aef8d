"""The seen twin's labels (``aux_gain_labels='seen2'``) against the env's six peeks, per rollout step,
along the episode: where the twin's extra cost lies.

Random legal 100-step episodes with the training's memory options. At each step it times the six
peeks of the env (the 'peek' labels) and, separately, what ``Rainbow`` does for 'seen2': sync the
``SeenScene`` twin to the observation (a rebuild, replaying the trajectory, whenever a new object
shows) and take max_b ``peek_path([a, b])`` for the six a. Medians per step range of the episode,
and the rebuilds counted. The static views (of the env and the twin: per configuration, not per
layout) are warmed on other layouts first, not timed; the timed layouts are new to both, as in training.

    python benchmarks/seen_labels.py [--episodes 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _report import emit
from env_step import _actions

from sb3_pointcloud.baselines import SeenScene
from search_coverage_envs.search_coverage import SearchCoverageEnv

ENV_KW = {"max_episode_steps": 100, "trail": True, "time_feature": True, "time_horizon": 100}
RANGES = ((0, 20), (20, 50), (50, 100))


def timed_pass(env, scene, plan) -> tuple[list[tuple[int, float, float, bool]], int]:
    """(step t, peek seconds, seen2 seconds, rebuilt) per step, and the number of rebuilds."""
    rows, rebuilds = [], 0
    for ep, acts in plan:
        obs, _ = env.reset(seed=ep)
        scene.reset()
        for t, a in enumerate(acts):
            t0 = time.perf_counter()
            [env.peek(b) for b in range(6)]
            t1 = time.perf_counter()
            before = scene.seen
            twin = scene.sync(obs)
            [max(twin.peek_path([a1, b]) for b in range(6)) for a1 in range(6)]
            t2 = time.perf_counter()
            rebuilt = scene.seen != before
            rebuilds += rebuilt
            rows.append((t, t1 - t0, t2 - t1, rebuilt))
            obs, *_ = env.step(a)
    return rows, rebuilds


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    plan = _actions(SearchCoverageEnv(**ENV_KW), 200 * args.episodes, seed=0)[: 2 * args.episodes]
    plan, warm = plan[: args.episodes], plan[args.episodes:]
    env = SearchCoverageEnv(**ENV_KW)  # no scan remembered from planning
    scene = SeenScene(env)
    timed_pass(env, scene, warm)  # warm the static views on other layouts
    rows, rebuilds = timed_pass(env, scene, plan)
    res = {"episodes": args.episodes, "steps": len(rows), "rebuilds": int(rebuilds), "ranges": {}}
    for lo, hi in RANGES:
        sel = [r for r in rows if lo <= r[0] < hi]
        res["ranges"][f"steps {lo}-{hi - 1}"] = {
            "peek_ms_median": round(1e3 * float(np.median([r[1] for r in sel])), 2),
            "seen2_ms_median": round(1e3 * float(np.median([r[2] for r in sel])), 2),
            "seen2_ms_mean": round(1e3 * float(np.mean([r[2] for r in sel])), 2),
            "seen2_ms_mean_on_rebuild": round(1e3 * float(np.mean([r[2] for r in sel if r[3]] or [np.nan])), 2),
            "rebuilds": int(sum(r[3] for r in sel)),
        }
    emit(res, args.json)


if __name__ == "__main__":
    main()
