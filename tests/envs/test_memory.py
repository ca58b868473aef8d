"""The episode-memory options (trail, time feature) and the mask in info, against the contract."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import search_coverage_envs  # noqa: F401
from search_coverage_envs.contract import ALL_LAYOUTS, TRAIL, ObsLayout, to_world
from search_coverage_envs.search_coverage import SearchCoverageEnv

SMALL = {"sensor_resolution": (80, 48)}
OPTIONS = [{"trail": lay.trail, "time_feature": lay.time_feature, "frontier": lay.frontier, "time_horizon": 30}
           for lay in ALL_LAYOUTS]
IDS = [f"trail={o['trail']}-time={o['time_feature']}-frontier={o['frontier']}" for o in OPTIONS]


@pytest.mark.parametrize("options", OPTIONS, ids=IDS)
def test_check_env_and_layout_of_every_option_set(options):
    env = gym.make("SearchCoverage-v0", **SMALL, **options)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    lay = ObsLayout.of_space(env.observation_space)
    assert (lay.trail, lay.time_feature) == (options["trail"], options["time_feature"])
    assert lay.frontier == options["frontier"]
    if not lay.frontier:  # the option sets without the frontier are named by their channel count alone
        assert ObsLayout.from_shape(env.observation_space.shape) == lay


@pytest.mark.parametrize("options", OPTIONS, ids=IDS)
def test_same_seed_same_observations_and_invariants(options, rng):
    def rollout(seed):
        env = SearchCoverageEnv(**SMALL, **options, max_episode_steps=30)
        lay = env.layout_spec
        obs, info = env.reset(seed=seed)
        out = [obs]
        r = np.random.default_rng(seed)
        for _ in range(40):
            assert env.observation_space.contains(obs)
            n = int(obs[:, lay.valid].sum())
            assert n - 1 == info["n_points"] <= env.config.map.max_points
            onehot = obs[:n, lay.onehot]
            assert (onehot.sum(1) == 1).all() and onehot[0, 0] == 1
            np.testing.assert_array_equal(info["action_mask"], env.action_masks().astype(np.int8))
            assert info["action_mask"].dtype == np.int8 and info["action_mask"].shape == (6,)
            obs, _, term, trunc, info = env.step(r.choice(np.flatnonzero(env.action_masks())))
            out.append(obs)
            if term or trunc:
                obs, info = env.reset()
        return np.stack(out)

    np.testing.assert_array_equal(rollout(2), rollout(2))


def test_trail_points_are_the_visited_cells_with_their_recency():
    env = SearchCoverageEnv(**SMALL, trail=True, trail_decay=0.5)
    lay = env.layout_spec
    env.reset(seed=0, options={"targets": [(8, 8), (3, 9)], "pose": (2, 2, 0)})
    for a in (0, 0, 4, 5, 2):  # forward, forward, turn, turn back, left
        obs, *_ = env.step(a)
    # Visits: (2,2) at t=0, (3,2) at 1, (4,2) at 2..4 (the turns stay), (4,3) at 5.
    expected = {(2, 2): 0.5**5, (3, 2): 0.5**4, (4, 2): 0.5**1, (4, 3): 1.0}
    rows = obs[obs[:, lay.class_channel(TRAIL)] == 1]
    cells = {tuple(np.floor(to_world(r[lay.xyz], env.grid_shape)[:2]).astype(int)): r[lay.index("visits")]
             for r in rows}
    assert cells.keys() == expected.keys()
    for cell, recency in expected.items():
        assert cells[cell] == pytest.approx(recency), cell
    assert (rows[:, lay.xyz][:, 2] == 0).all()  # at floor level
    others = obs[(obs[:, lay.class_channel(TRAIL)] == 0)]
    assert (others[:, lay.index("visits")] == 0).all()


def test_trail_keeps_the_newest_visits_within_its_reserved_rows():
    env = SearchCoverageEnv(**SMALL, trail=True, trail_points=3, max_points=200)
    lay = env.layout_spec
    env.reset(seed=0, options={"targets": [(8, 8), (3, 9)], "pose": (2, 2, 0)})
    for _ in range(6):
        obs, *_, info = env.step(0) if env.action_masks()[0] else env.step(4)
    n_trail = int(obs[:, lay.class_channel(TRAIL)].sum())
    assert n_trail == 3
    assert sorted(obs[obs[:, lay.class_channel(TRAIL)] == 1, lay.index("visits")])[-1] == 1.0
    assert info["n_points"] <= 200
    with pytest.raises(ValueError, match="trail reserves"):
        SearchCoverageEnv(**SMALL, trail=True, trail_points=100, max_points=200)


def test_time_left_counts_down_on_the_agent_row_only():
    env = SearchCoverageEnv(**SMALL, time_feature=True, max_episode_steps=4)
    lay = env.layout_spec
    obs, _ = env.reset(seed=0)
    seen = [obs[0, lay.index("time_left")]]
    for _ in range(4):
        obs, *_ = env.step(4)
        seen.append(obs[0, lay.index("time_left")])
        assert (obs[1:, lay.index("time_left")] == 0).all()
    np.testing.assert_allclose(seen, [1.0, 0.75, 0.5, 0.25, 0.0])
    # Under gym.make the limit is TimeLimit's, so the horizon is given explicitly.
    made = gym.make("SearchCoverage-v0", **SMALL, time_feature=True, time_horizon=10, max_episode_steps=10)
    obs, _ = made.reset(seed=0)
    obs, *_ = made.step(4)
    assert obs[0, lay.index("time_left")] == pytest.approx(0.9)


def test_memory_options_refuse_bad_values():
    with pytest.raises(ValueError, match="time_horizon"):
        gym.make("SearchCoverage-v0", **SMALL, time_feature=True)
    with pytest.raises(ValueError, match="trail_decay"):
        SearchCoverageEnv(**SMALL, trail=True, trail_decay=0.0)
    with pytest.raises(ValueError, match="trail must be True or False"):
        SearchCoverageEnv(**SMALL, trail="yes")
    with pytest.raises(ValueError, match="no observation layout has 15 channels"):
        ObsLayout.from_n_channels(15)
