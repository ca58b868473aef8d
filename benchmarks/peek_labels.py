"""The gain head's labels: six peeks and a step, per second, with each pose's scan kept for the
layout (the env since session 17) against kept until the next step only (before), same run.

Both envs follow the same random legal action sequence over 100-step episodes with the
training's memory options (trail, time feature). Noiseless scans (the default sensor) do not
depend on the map, so a pose peeked at one step and reached or peeked again later need not be
cast again; with depth noise each step draws new noise and the memo lasts one step either way.
A plain step (no peeks) is timed too, for the labels' share of a rollout step.

    python benchmarks/peek_labels.py [--steps 600] [--repeats 5] [--json PATH]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _report import emit
from env_step import _actions

from search_coverage_envs.search_coverage import SearchCoverageEnv

ENV_KW = {"max_episode_steps": 100, "trail": True, "time_feature": True, "time_horizon": 100}


class StepMemo(SearchCoverageEnv):
    """The env before: every step forgets the scans it memoised."""

    def _scan_into_map(self, pose):
        gained = super()._scan_into_map(pose)
        self._peek_memo = {}
        return gained


def time_labelled(env, plan, peek: bool = True) -> float:
    """Rollout steps per second: (six peeks, then) the step, along ``plan``."""
    n = 0
    t0 = time.perf_counter()
    for ep, acts in plan:
        env.reset(seed=ep)
        for a in acts:
            if peek:
                [env.peek(b) for b in range(6)]
            env.step(a)
            n += 1
    return n / (time.perf_counter() - t0)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    new, old = SearchCoverageEnv(**ENV_KW), StepMemo(**ENV_KW)
    plan = _actions(new, args.steps, seed=0)
    for env in (new, old):  # the static views of every pose, once per process: not timed
        time_labelled(env, plan)
    runs = {"layout_memo": [], "step_memo": [], "plain_step": []}
    for _ in range(args.repeats):
        runs["layout_memo"].append(time_labelled(new, plan))
        runs["step_memo"].append(time_labelled(old, plan))
        runs["plain_step"].append(time_labelled(new, plan, peek=False))
    med = {k: float(np.median(v)) for k, v in runs.items()}
    ratios = [a / b for a, b in zip(runs["layout_memo"], runs["step_memo"])]
    res = {
        "steps": args.steps,
        "labelled_steps_per_s_layout_memo_median": round(med["layout_memo"], 1),
        "labelled_steps_per_s_step_memo_median": round(med["step_memo"], 1),
        "plain_steps_per_s_median": round(med["plain_step"], 1),
        "ratio_layout_over_step_memo_median": round(float(np.median(ratios)), 2),
        "runs": {k: [round(v, 1) for v in vals] for k, vals in runs.items()},
        "ratios": [round(r, 2) for r in ratios],
    }
    emit(res, args.json)


if __name__ == "__main__":
    main()
