"""The masked algorithms on an env that is not ours: SB3's policies, sb3-contrib's masks."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from sb3_contrib.common.wrappers import ActionMasker

from sb3_pointcloud import MaskedDQN, MaskedQRDQN, Rainbow
from sb3_pointcloud.buffers import PointCloudReplayBuffer, is_point_cloud_space


class Corridor(gym.Env):
    """Cells 0..n-1; actions: 0 left, 1 right, 2 jump two right (illegal where a wall is).
    The goal at the right end pays 1; every step costs 0.01. Jumps are legal on even cells only."""

    def __init__(self, n: int = 7):
        self.n = n
        self.observation_space = spaces.Box(0, 1, (n,), np.float32)
        self.action_space = spaces.Discrete(3)

    def _obs(self):
        o = np.zeros(self.n, np.float32)
        o[self.pos] = 1
        return o

    def masks(self):
        return np.array([self.pos > 0, True, self.pos % 2 == 0 and self.pos + 2 < self.n])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, a):
        if not self.masks()[a]:
            raise AssertionError(f"illegal action {a} executed at {self.pos}")
        self.pos = max(self.pos - 1, 0) if a == 0 else min(self.pos + (1 if a == 1 else 2), self.n - 1)
        self.t += 1
        done = self.pos == self.n - 1
        return self._obs(), (1.0 if done else -0.01), done, self.t >= 30, {}


def _masked_env():
    return ActionMasker(Corridor(), lambda env: env.unwrapped.masks())


@pytest.mark.slow
@pytest.mark.parametrize("algo", [MaskedDQN, MaskedQRDQN, Rainbow])
def test_mlp_policy_on_an_action_masker_env_learns_the_shortest_path(algo):
    # QR-DQN: 25 quantiles, not sb3-contrib's 200, whose (B, 200, 200) loss made this test 9x DQN's.
    extra = {Rainbow: {"policy_kwargs": {"n_atoms": 21, "v_min": -1.0, "v_max": 1.5}},
             MaskedQRDQN: {"policy_kwargs": {"n_quantiles": 25}}}.get(algo, {})
    model = algo("MlpPolicy", _masked_env(), learning_starts=100, buffer_size=5000, learning_rate=2e-3,
                 target_update_interval=100, exploration_fraction=0.3, gamma=0.95, seed=0, train_freq=1, **extra)
    assert not model.replay_buffer.compress  # plain storage for a non-point-cloud space
    model.learn(3000)
    env = _masked_env()
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        a, _ = model.predict(obs, deterministic=True, action_masks=env.action_masks())
        obs, r, term, trunc, _ = env.step(int(a))
        steps, done = steps + 1, term or trunc
    # Shortest path 0 -> 2 -> 4 -> 6 by jumps: 3 steps (walking takes 6).
    assert term and steps == 3, steps


def test_collision_reward_is_a_number_a_callable_or_the_envs_peek():
    env = _masked_env()
    for value, expected in ((-0.5, -0.5), (lambda e, a: -float(a), -2.0), (None, 0.0)):
        model = MaskedDQN("MlpPolicy", env, learning_starts=10, buffer_size=100, collision_reward=value)
        model.learn(1)
        assert model._collision_reward(0, 2) == expected
    with pytest.raises(ValueError, match="collision_reward must be"):
        MaskedDQN("MlpPolicy", env, collision_reward="big")


def test_packed_storage_is_chosen_for_the_point_cloud_layout_only():
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    ours = SearchCoverageEnv(sensor_resolution=(8, 6)).observation_space
    assert is_point_cloud_space(ours)
    assert not is_point_cloud_space(spaces.Box(0, 1, (513, 11), np.float32))  # other bounds
    assert not is_point_cloud_space(spaces.Box(-1, 1, (7,), np.float32))
    assert PointCloudReplayBuffer(10, ours, spaces.Discrete(6), device="cpu").compress
    with pytest.raises(ValueError, match="compress must be"):
        PointCloudReplayBuffer(10, ours, spaces.Discrete(6), device="cpu", compress="yes")


ALGOS = [MaskedDQN, MaskedQRDQN, Rainbow]


def _small(algo, env, **kw):
    extra = {"n_atoms": 11, "v_min": -1.0, "v_max": 1.5} if algo is Rainbow else {}
    return algo("MlpPolicy", env, learning_starts=20, buffer_size=500, policy_kwargs={"net_arch": [16], **extra},
                seed=0, **kw)


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_round_trip_gives_identical_predictions(algo, tmp_path):
    model = _small(algo, _masked_env())
    model.learn(100)
    obs = np.eye(7, dtype=np.float32)
    masks = np.ones((7, 3), bool)
    before = model.predict(obs, deterministic=True, action_masks=masks)[0]
    model.save(tmp_path / "m.zip")
    loaded = algo.load(tmp_path / "m.zip", env=_masked_env())
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True, action_masks=masks)[0], before)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("algo", ALGOS)
def test_predict_on_single_and_vectorized_observations(algo):
    model = _small(algo, _masked_env())
    one = np.eye(7, dtype=np.float32)[3]
    a, _ = model.predict(one, deterministic=True, action_masks=[True, True, False])
    assert np.ndim(a) == 0 and int(a) in (0, 1)
    batch, _ = model.predict(np.stack([one, one]), deterministic=True, action_masks=[[True, False, False]] * 2)
    assert batch.shape == (2,) and (batch == 0).all()
    with pytest.raises(ValueError, match="shape"):
        model.predict(np.stack([one, one]), action_masks=[True, True, True])


@pytest.mark.parametrize("algo", ALGOS)
def test_vec_env_of_several_envs_callbacks_logging_and_learn_continued(algo, tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    class Count(BaseCallback):
        calls = 0

        def _on_step(self):
            Count.calls += 1
            return True

    env = make_vec_env(_masked_env, n_envs=3, seed=0)
    model = _small(algo, env)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(150, callback=Count())
    first = model.num_timesteps
    assert first >= 150 and Count.calls == first // 3  # one call per VecEnv step of 3 envs
    model.learn(60, reset_num_timesteps=False)
    assert model.num_timesteps >= first + 60
    header = (tmp_path / "progress.csv").read_text().splitlines()[0]
    assert "rollout/illegal_proposal_rate" in header and "train/loss" in header


def test_rainbow_takes_images_and_dict_observations():
    class Pictures(gym.Env):
        observation_space = spaces.Box(0, 255, (36, 36, 1), np.uint8)
        action_space = spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self.observation_space.sample(), {}

        def step(self, a):
            return self.observation_space.sample(), 0.0, False, False, {}

        def action_masks(self):
            return np.array([True, False])

    class Dicts(Pictures):
        observation_space = spaces.Dict({"x": spaces.Box(-1, 1, (3,), np.float32)})

    for env, policy in ((Pictures(), "CnnPolicy"), (Dicts(), "MultiInputPolicy")):
        model = Rainbow(policy, env, learning_starts=5, buffer_size=50, batch_size=4, policy_kwargs={"n_atoms": 5})
        model.learn(12)
        a, _ = model.predict(env.reset()[0], deterministic=True, action_masks=env.action_masks())
        assert int(a) == 0
