"""Full-coverage counts of the default scene: visit every legal pose of random layouts.

Reports the best reachable |T|+|F| (the most return any policy could collect, plus the first
scan) and |T|+|F|+|W| at full coverage, against the paper's V_max = 415 and the 512 points.

    python scripts/calibrate.py --layouts 20 [--env-kwargs target_height=1.1 ...]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from search_coverage_envs.config import FLOOR, TARGET, WALL
from search_coverage_envs.search_coverage import SearchCoverageEnv


def full_coverage(env: SearchCoverageEnv, seed: int) -> dict[str, int]:
    env.reset(seed=seed)
    free = np.argwhere(~env._blocked)
    for x, y in free:
        for h in range(4):
            keys, reps = env.view.scan((int(x), int(y), h))
            env.map.insert(keys, reps)
    c = env.map.counts
    return {"T": int(c[TARGET]), "F": int(c[FLOOR]), "W": int(c[WALL])}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layouts", type=int, default=20)
    p.add_argument("--env-kwargs", nargs="*", default=[], help="key=value pairs (floats)")
    p.add_argument("--out", default=None, help="optional JSON file")
    args = p.parse_args(argv)
    kwargs = {k: float(v) for k, v in (kv.split("=", 1) for kv in args.env_kwargs)}
    env = SearchCoverageEnv(**kwargs)
    rows = [full_coverage(env, seed) for seed in range(args.layouts)]
    tf = np.array([r["T"] + r["F"] for r in rows])
    tfw = np.array([r["T"] + r["F"] + r["W"] for r in rows])
    summary = {
        "layouts": args.layouts,
        "env_kwargs": kwargs,
        "T": [min(r["T"] for r in rows), float(np.mean([r["T"] for r in rows])), max(r["T"] for r in rows)],
        "F": [min(r["F"] for r in rows), float(np.mean([r["F"] for r in rows])), max(r["F"] for r in rows)],
        "W": [min(r["W"] for r in rows), float(np.mean([r["W"] for r in rows])), max(r["W"] for r in rows)],
        "T+F": [int(tf.min()), float(tf.mean()), int(tf.max())],
        "T+F+W": [int(tfw.min()), float(tfw.mean()), int(tfw.max())],
    }
    print(json.dumps(summary, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
