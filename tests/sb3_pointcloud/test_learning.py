"""Learning sanity: on a tiny configuration each algorithm beats the random-legal policy.

Fixed seeds, a 40 x 24 sensor, 30-step episodes and a tiny network keep it CI-sized (about
half a minute per algorithm on 2 cores). The evaluation uses 10 held-out layouts, masked
deterministic actions, against a random legal policy on the same layouts.
"""

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN, MaskedQRDQN, Rainbow
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = {"sensor_resolution": (40, 24), "max_points": 192, "max_episode_steps": 30}
EX = {"arch": "Cs16h2", "k": 12, "embed_dim": 16, "block_dims": (32,), "attn_dim": 32, "egocentric": True}


def _mean_return(policy_fn, n=10):
    env = SearchCoverageEnv(**KW)
    returns = []
    for ep in range(n):
        obs, _ = env.reset(seed=1000 + ep)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy_fn(obs, env.action_masks()))
            total += r
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))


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
    MaskedDQN: ({}, {"learning_rate": 1e-3}, 3000),
    MaskedQRDQN: ({"n_quantiles": 16}, {"learning_rate": 1e-3}, 4500),
    Rainbow: ({"n_atoms": 51, "v_max": 300.0}, {"learning_rate": 1e-3}, 4500),
}


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(CONFIGS))
def test_beats_random_legal_on_a_tiny_env(algo):
    head, extra, steps = CONFIGS[algo]
    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**KW)), n_envs=1, seed=0)
    model = algo("PointCloudPolicy", env, policy_kwargs={"features_extractor_kwargs": EX, "net_arch": [64], **head},
                 learning_starts=300, buffer_size=20_000, batch_size=32, train_freq=2, gradient_steps=1,
                 target_update_interval=300, exploration_fraction=0.5, exploration_final_eps=0.05, seed=0,
                 gamma=0.95, **extra)
    model.learn(steps)
    learned = _mean_return(lambda o, m: int(model.predict(o, deterministic=True, action_masks=m)[0]))
    baseline = _random_return()
    print(f"{algo.__name__}: {learned:.1f} vs random legal {baseline:.1f}")
    assert learned > baseline, (learned, baseline)
