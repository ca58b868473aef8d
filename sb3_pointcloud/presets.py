"""The small configurations that the tests, the scripts and the benchmarks share, written once.

- ``TINY_ENV`` / ``TINY_EXTRACTOR``: a 40 x 24 sensor and a narrow net, for tests of behaviour
  (seconds per model);
- ``TINY_LEARNING_*``: the tiny learning check (``tests/sb3_pointcloud/test_learning.py``,
  ``scripts/tiny_learning.py``): 30-step episodes, the algorithm
  settings, each algorithm's head, and :func:`tiny_learning_return` on held-out layouts 1000+.

The shipped training presets live elsewhere: ``extractor.CPU_PRESET`` and ``zoo_configs/``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

TINY_ENV = {"sensor_resolution": (40, 24), "max_points": 192}
TINY_EXTRACTOR = {"arch": "Cs16h2", "k": 8, "embed_dim": 16, "block_dims": (32,), "attn_dim": 32}

TINY_LEARNING_ENV = {**TINY_ENV, "max_episode_steps": 30}
TINY_LEARNING_EXTRACTOR = {"arch": "Cs16h2", "k": 12, "embed_dim": 16, "block_dims": (32,), "attn_dim": 32}
TINY_LEARNING_ALGO = {"learning_starts": 300, "buffer_size": 20_000, "batch_size": 32, "train_freq": 2,
                      "gradient_steps": 1, "target_update_interval": 300, "exploration_fraction": 0.5,
                      "exploration_final_eps": 0.05, "gamma": 0.95}
TINY_LEARNING_HEADS = {"masked_dqn": {}, "masked_qrdqn": {"n_quantiles": 16}, "rainbow": {"n_atoms": 51}}


def tiny_vec_env(n_envs: int = 1, seed: int | None = 0, **env_kwargs):
    """A VecEnv of collision-free ``SearchCoverageEnv(**TINY_ENV, **env_kwargs)``."""
    from stable_baselines3.common.env_util import make_vec_env

    from search_coverage_envs.search_coverage import SearchCoverageEnv

    from .wrappers import CollisionFreeWrapper

    kw = {**TINY_ENV, **env_kwargs}
    return make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw)), n_envs=n_envs, seed=seed)


def tiny_learning_return(policy_fn: Callable[[np.ndarray, np.ndarray], int], n: int = 10,
                         env_kwargs: dict | None = None) -> tuple[float, float]:
    """Mean return of ``policy_fn(obs, masks) -> action`` over layouts 1000..1000+n, and the share
    of rotations it chose."""
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(**(env_kwargs or TINY_LEARNING_ENV))
    returns, rotations, total = [], 0, 0
    for ep in range(n):
        obs, _ = env.reset(seed=1000 + ep)
        ret, done = 0.0, False
        while not done:
            a = policy_fn(obs, env.action_masks())
            rotations += a >= 4
            total += 1
            obs, r, term, trunc, _ = env.step(a)
            ret += r
            done = term or trunc
        returns.append(ret)
    return float(np.mean(returns)), rotations / total
