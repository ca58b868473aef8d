"""Learning sanity: on a tiny configuration each algorithm beats the random-legal policy.

Fixed seeds, a 40 x 24 sensor, 30-step episodes and a tiny network keep it CI-sized (about
half a minute per algorithm on 2 cores). The evaluation uses 10 held-out layouts, masked
deterministic actions, against a random legal policy on the same layouts.
"""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN, MaskedQRDQN, Rainbow
from sb3_pointcloud.presets import (
    TINY_LEARNING_ALGO,
    TINY_LEARNING_ENV,
    TINY_LEARNING_EXTRACTOR,
    TINY_LEARNING_HEADS,
    tiny_learning_return,
)
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = TINY_LEARNING_ENV
EX = {**TINY_LEARNING_EXTRACTOR, "egocentric": True}


def _mean_return(policy_fn, n=10):
    return tiny_learning_return(policy_fn, n)[0]


def _random_return():
    rng = np.random.default_rng(0)
    return _mean_return(lambda o, m: int(rng.choice(np.flatnonzero(m))))


# (policy kwargs, algorithm kwargs, env steps), egocentric points. Measured with
# scripts/tiny_learning.py (seed 0 here): see the README's learning figures.
# MaskedQRDQN here is bimodal: on some seeds it settles on turning in place (31.7 points), and
# which seeds do is decided by float rounding (1e-7 differences in a gradient flip it). At 3,000
# steps that hit 3 of 4 seeds after the fused embedding block (issue 12) and 0 of 5 before; at
# 4,500 steps 1 of 4 (seeds 0-3: 199.2, 177.0, 30.5, 128.1, one thread). See docs/results.md.
CONFIGS = {
    MaskedDQN: (TINY_LEARNING_HEADS["masked_dqn"], {"learning_rate": 1e-3}, 3000),
    MaskedQRDQN: (TINY_LEARNING_HEADS["masked_qrdqn"], {"learning_rate": 1e-3}, 4500),
    Rainbow: ({**TINY_LEARNING_HEADS["rainbow"], "v_max": 300.0}, {"learning_rate": 1e-3}, 4500),
}


@pytest.fixture
def one_thread():
    """The float order of a reduction depends on the thread count, and these fixed-seed outcomes on
    the float order: one thread, whatever the machine's cores or the tests before."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(CONFIGS))
def test_beats_random_legal_on_a_tiny_env(algo, one_thread):
    head, extra, steps = CONFIGS[algo]
    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**KW)), n_envs=1, seed=0)
    model = algo("PointCloudPolicy", env, policy_kwargs={"features_extractor_kwargs": EX, "net_arch": [64], **head},
                 seed=0, **TINY_LEARNING_ALGO, **extra)
    model.learn(steps)
    learned = _mean_return(lambda o, m: int(model.predict(o, deterministic=True, action_masks=m)[0]))
    baseline = _random_return()
    print(f"{algo.__name__}: {learned:.1f} vs random legal {baseline:.1f}")
    assert learned > baseline, (learned, baseline)
