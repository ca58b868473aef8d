"""Learning on the tiny test configuration: one algorithm against random legal, same layouts.

The figures in the README's "known problem" (and the learning test's budgets) come from here:

    python scripts/tiny_learning.py --algo masked_dqn --steps 3000
    python scripts/tiny_learning.py --algo masked_qrdqn --steps 6000
    python scripts/tiny_learning.py --algo rainbow --steps 6000 [--no-per]
    python scripts/tiny_learning.py --algo rainbow --steps 3000 --v-max 300 [--plain] --no-side

``--plain``: C51 without dueling, spectral norm, n-step, PER and double Q. ``--no-side``: the
side store is kept out of the batches (its transitions are stored but never sampled).
``--no-masked-targets``: TD targets over all next actions (the behaviour before masked
targets); ``--trail`` / ``--time-feature``: the env's episode-memory options.
``scripts/ablation.py`` runs the grid of these over seeds.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper, Rainbow
from sb3_pointcloud.algorithms import ALGORITHMS as ALGOS
from sb3_pointcloud.presets import (
    TINY_LEARNING_ALGO,
    TINY_LEARNING_ENV,
    TINY_LEARNING_EXTRACTOR,
    TINY_LEARNING_HEADS,
    tiny_learning_return,
)
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = TINY_LEARNING_ENV
EX = TINY_LEARNING_EXTRACTOR


def evaluate(policy_fn, n: int = 10, env_kw: dict | None = None) -> tuple[float, float]:
    """Mean return over layouts 1000..1000+n, and the share of rotations chosen."""
    return tiny_learning_return(policy_fn, n, env_kw)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=sorted(ALGOS), default="masked_dqn")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--v-max", type=float, default=200.0)
    p.add_argument("--no-per", action="store_true")
    p.add_argument("--plain", action="store_true")
    p.add_argument("--no-side", action="store_true")
    p.add_argument("--side-fraction", type=float, default=None)
    p.add_argument("--egocentric", action="store_true", help="points in the agent's frame (extractor option)")
    p.add_argument("--no-masked-targets", action="store_true", help="TD targets over all next actions")
    p.add_argument("--trail", action="store_true", help="env option: the visited cells as points")
    p.add_argument("--time-feature", action="store_true", help="env option: the time left on the agent row")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print(run(args))


def run(args) -> dict:
    """Train and evaluate one configuration; returns the figures."""
    warnings.simplefilter("ignore")
    algo = ALGOS[args.algo]
    pk = {"features_extractor_kwargs": dict(EX, egocentric=args.egocentric), "net_arch": [64]}
    kw = dict(TINY_LEARNING_ALGO, learning_rate=args.lr, seed=args.seed, masked_targets=not args.no_masked_targets)
    env_kw = {**KW, "trail": args.trail, "time_feature": args.time_feature}
    if args.trail:  # the trail gets rows of its own: the map keeps the same 192-point budget
        env_kw.update(trail_points=32, max_points=KW["max_points"] + 32)
    pk.update(TINY_LEARNING_HEADS[args.algo])
    if algo is Rainbow:
        pk.update(v_max=args.v_max)
        kw["prioritized"] = not args.no_per
        if args.plain:
            pk.update(dueling=False, spectral_norm=False)
            kw.update(prioritized=False, n_steps=1, double_q=False)
    if args.no_side or args.side_fraction is not None:
        kw["replay_buffer_kwargs"] = {"side_fraction": 0.0 if args.no_side else args.side_fraction}
    rng = np.random.default_rng(0)
    random_ret, _ = evaluate(lambda o, m: int(rng.choice(np.flatnonzero(m))), env_kw=env_kw)
    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**env_kw)), n_envs=1, seed=args.seed)
    model = algo("PointCloudPolicy", env, policy_kwargs=pk, **kw)
    t0 = time.time()
    model.learn(args.steps)
    ret, rot = evaluate(lambda o, m: int(model.predict(o, deterministic=True, action_masks=m)[0]), env_kw=env_kw)
    return {"return": round(ret, 2), "random_legal": round(random_ret, 2), "rotations": round(rot, 3),
            "seconds": round(time.time() - t0, 1), **vars(args)}


if __name__ == "__main__":
    main()
