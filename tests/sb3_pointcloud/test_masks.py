"""The one home of the mask convention: reading masks from envs and VecEnvs, and which agents take them."""

import gymnasium as gym
import numpy as np
import pytest
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper
from sb3_pointcloud.baselines import make_baseline
from sb3_pointcloud.evaluation import EpsilonGreedy, LoopBreaker
from sb3_pointcloud.masks import env_masks, supports_masks
from sb3_pointcloud.presets import TINY_ENV
from search_coverage_envs.search_coverage import SearchCoverageEnv

SMALL = TINY_ENV


def test_env_masks_through_wrappers_and_vec_envs_agree_with_the_env():
    inner = SearchCoverageEnv(**SMALL)
    wrapped = gym.wrappers.RecordEpisodeStatistics(CollisionFreeWrapper(inner))
    wrapped.reset(seed=3)
    np.testing.assert_array_equal(env_masks(wrapped), inner.action_masks())
    vec = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**SMALL)), n_envs=2, seed=0)
    vec.reset()
    m = env_masks(vec)
    assert m.shape == (2, 6) and m.dtype == bool
    np.testing.assert_array_equal(m, np.stack([e.unwrapped.action_masks() for e in vec.envs]))


class _UsersAgent:
    def predict(self, obs, state=None, episode_start=None, deterministic=True, action_masks=None):
        return 0, state


class _UsersPlainAgent:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return 0, state


def test_supports_masks_declared_typed_and_duck_typed():
    env = CollisionFreeWrapper(SearchCoverageEnv(**SMALL))
    from sb3_pointcloud import Rainbow

    assert supports_masks(Rainbow("PointCloudPolicy", make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**SMALL))),
                                  buffer_size=10, policy_kwargs={"features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}}))
    assert not supports_masks(make_baseline("greedy", env))  # reads the env's masks itself
    assert supports_masks(EpsilonGreedy(_UsersPlainAgent(), 0.1, 6)) and supports_masks(LoopBreaker(_UsersAgent(), 6))
    assert supports_masks(_UsersAgent()) and not supports_masks(_UsersPlainAgent())
    box = gym.make("CartPole-v1")
    assert not supports_masks(PPO("MlpPolicy", box, n_steps=8))
    assert MaskablePPO.predict.__name__ == "predict" and supports_masks(MaskablePPO.__new__(MaskablePPO))


@pytest.mark.parametrize("bad, message", [
    (np.array([1.0, np.nan, 0, 0, 0, 0]), "got values such as \\[nan\\]"),
    (np.array([0.5, 1, 0, 0, 0, 0]), "got values such as \\[0.5\\]"),
    (np.array([2, 1, 0, 0, 0, 0]), "got values such as \\[2\\]"),
    (np.zeros(6, dtype=bool), "row 0 allows no action"),
    (np.ones(5, dtype=bool), "must have shape \\(6,\\)"),
    (np.array(["1"] * 6), "must be booleans or 0/1 numbers"),
])
def test_env_masks_are_checked_as_the_env_returns_them_before_any_cast(bad, message):
    """A NaN or 0.5 mask was cast to True ("legal") before it was checked: the agent collided."""
    import gymnasium as gym

    from sb3_pointcloud.masks import env_masks

    class BadMasks(gym.Env):
        observation_space = gym.spaces.Box(0, 1, (2,))
        action_space = gym.spaces.Discrete(6)

        def action_masks(self):
            return bad

    with pytest.raises(ValueError, match=message):
        env_masks(BadMasks())
