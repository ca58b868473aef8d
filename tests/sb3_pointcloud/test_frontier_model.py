"""An agent on the frontier observation: its raster reads the frontier class, and its saved model
names the layout, so that the plain SB3 API refuses an env whose observation has the same shape
but other channels (the time feature's)."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper, Rainbow
from sb3_pointcloud.buffers import ObsCodec
from sb3_pointcloud.extractor import _to_agent_frame
from sb3_pointcloud.model_files import model_env_options
from sb3_pointcloud.presets import TINY_ENV, TINY_EXTRACTOR
from search_coverage_envs.contract import FRONTIER, ObsLayout
from search_coverage_envs.search_coverage import SearchCoverageEnv

FRONTIER_ENV = {**TINY_ENV, "frontier": True, "frontier_points": 16}
TINY = {"policy_kwargs": {"features_extractor_kwargs": {**TINY_EXTRACTOR, "raster_size": 9, "raster_dim": 16},
                          "net_arch": [32], "n_atoms": 11, "v_max": 100.0},
        "learning_starts": 30, "buffer_size": 1000, "batch_size": 16, "seed": 0}


def _env(**kw):
    return make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw)), n_envs=1, seed=0)


def test_the_raster_counts_the_frontier_rows():
    env = SearchCoverageEnv(**FRONTIER_ENV)
    model = Rainbow("PointCloudPolicy", _env(**FRONTIER_ENV), **TINY)
    raster = model.policy.q_net.features_extractor.raster
    lay = env.layout_spec
    assert lay.class_channel(FRONTIER) in raster.channels
    obs, _ = env.reset(seed=2)
    n_front = int(obs[:, lay.class_channel(FRONTIER)].sum())
    assert n_front > 0
    t = th.as_tensor(obs)[None]
    grid = raster.grid(t, _to_agent_frame(t)[1], t[..., -1] > 0.5)[0]
    k = raster.channels.index(lay.class_channel(FRONTIER))
    # The default extent (2.0) holds the whole scene from any pose: every frontier row is counted.
    assert th.expm1(grid[k]).sum().item() == pytest.approx(n_front, abs=1e-3)


def test_a_frontier_model_saves_its_layout_and_refuses_a_same_shaped_env(tmp_path):
    model = Rainbow("PointCloudPolicy", _env(**FRONTIER_ENV), **TINY)
    model.learn(60)
    path = str(tmp_path / "frontier.zip")
    model.save(path)
    loaded = Rainbow.load(path)
    assert ObsLayout.of_space(loaded.observation_space) == ObsLayout(frontier=True)
    assert model_env_options(path)["frontier"] is True
    assert model_env_options(path)["frontier_points"] == 16
    assert ObsCodec(loaded.observation_space).layout == ObsLayout(frontier=True)
    timed = _env(**TINY_ENV, time_feature=True, max_episode_steps=65)
    assert timed.observation_space.shape == loaded.observation_space.shape
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        Rainbow.load(path, env=timed)
    again = Rainbow.load(path, env=_env(**FRONTIER_ENV))
    obs = again.get_env().reset()
    action, _ = again.predict(obs, deterministic=True)
    assert 0 <= int(action[0]) < 6
    with th.no_grad():  # the same weights (float sums in another order: not bit-equal)
        np.testing.assert_allclose(again.policy.q_net(th.as_tensor(obs)).numpy(),
                                   loaded.policy.q_net(th.as_tensor(obs)).numpy(), rtol=1e-4)
