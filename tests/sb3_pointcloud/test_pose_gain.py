"""The ``pose`` gain reader: the cloud as the pose an action leads to sees it.

Checked against the simulator (the moved cloud is where the env's next observation puts the same
points) and against a second route to the same grid (the agent row moved to the new pose in
world coordinates, the points left where they are), not against the transform's own arithmetic."""

import numpy as np
import pytest
import torch as th
from test_aux_gain import TINY, TINY_EX, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import Rainbow
from sb3_pointcloud.experiment import make_env
from sb3_pointcloud.extractor import HEAD, PointCloudExtractor, _to_agent_frame, action_pose_changes
from sb3_pointcloud.masks import env_masks
from sb3_pointcloud.point_ops import to_pose_frame
from search_coverage_envs.contract import next_pose, scale, to_world

POSE_KW = {"aux_gain_coef": 1.0, "policy_kwargs": {**TINY["policy_kwargs"], "gain_reader": "pose",
                                                  "features_extractor_kwargs": {**TINY_EX, "egocentric": True,
                                                                                "raster_size": 9}}}


def _map_points(obs: np.ndarray) -> th.Tensor:
    """The valid map rows of one observation in the agent's frame, (n, 3)."""
    o = th.as_tensor(obs[None])
    _, ego = _to_agent_frame(o)
    valid = o[0, :, -1] > 0.5
    valid[0] = False  # the agent row
    return ego[0][valid]


def _pose_that_sees(env, action):
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        for _ in range(4):  # turn until the cloud has something in it (a pose may face a wall at close range)
            if len(_map_points(obs)) >= 20:
                break
            obs, *_ = env.step(5)
        if len(_map_points(obs)) >= 20 and env_masks(env)[action]:
            return obs
    pytest.fail(f"no layout of 20 lets action {action} move from a pose that sees anything")


@pytest.mark.parametrize("action", range(6))
def test_moved_cloud_is_what_the_next_pose_sees(action):
    # Each point already seen lands, after the move, where the env's next observation puts it:
    # the map only grows (nothing is dropped at this size), so every moved point has an exact match.
    env = make_env("SearchCoverage-v0", {"trail": False, "time_feature": False}, 20)
    change = action_pose_changes(1.0 / scale(env.unwrapped.grid_shape))[action]
    obs = _pose_that_sees(env, action)
    seen = _map_points(obs)
    before = to_pose_frame(seen, *change)
    obs, *_ = env.step(action)
    after = _map_points(obs).double()
    assert float(th.cdist(before.double(), after).min(dim=1).values.max()) < 1e-5
    # the control: every action changes the frame, so the cloud as it was does not match
    assert float(th.cdist(seen.double(), after).min(dim=1).values.max()) > 0.1


def test_raster_at_poses_is_the_grid_of_the_agent_row_moved_in_the_world():
    env = make_env("SearchCoverage-v0", {"trail": True, "time_feature": True, "time_horizon": 20}, 20)
    ext = PointCloudExtractor(env.observation_space, **{**TINY_EX, "egocentric": True, "raster_size": 11})
    grid_shape = env.unwrapped.grid_shape
    cell = 1.0 / scale(grid_shape)
    obs = _pose_that_sees(env, 0)
    # the pose from the agent row: its cell (the row sits at the cell centre) and heading
    wx, wy, _ = to_world(obs[0, :3].astype(np.float64), grid_shape)
    x, y = int(round(wx - 0.5)), int(round(wy - 0.5))
    h = int(round(np.arctan2(obs[0, HEAD.start + 1], obs[0, HEAD.start]) / (np.pi / 2))) % 4
    o = th.as_tensor(obs[None])
    with th.no_grad():
        at_poses = ext.raster_at_poses(o, action_pose_changes(cell))  # (1, 6, raster_dim)
        assert at_poses.shape == (1, 6, ext.raster.dim)
        for a in range(6):
            nx, ny, nh = next_pose((x, y, h), a)
            other = o.clone()  # the agent row at the new pose: world position and heading
            other[0, 0, 0] += (nx - x) * cell
            other[0, 0, 1] += (ny - y) * cell
            other[0, 0, HEAD.start] = float(np.cos(nh * np.pi / 2))
            other[0, 0, HEAD.start + 1] = float(np.sin(nh * np.pi / 2))
            mask = other[..., -1] > 0.5
            direct = ext.raster(other, _to_agent_frame(other)[1], mask)
            th.testing.assert_close(at_poses[:, a], direct, atol=1e-5, rtol=1e-5)
        # the poses differ: the reader sees six different grids
        assert float((at_poses[0, 0] - at_poses[0, 4]).abs().max()) > 1e-4


def test_rainbow_with_the_pose_reader_learns_saves_and_loads(tmp_path):
    env = _env(n_envs=1)
    model = Rainbow("PointCloudPolicy", env, **{**TINY, **POSE_KW})
    # the cell comes from the env's grid
    assert model.q_net.gain_pose_cell == pytest.approx(1.0 / scale(env.get_attr("grid_shape")[0]))
    before = [p.detach().clone() for p in model.q_net.gain_head.parameters()]
    model.learn(60)
    assert any(not th.equal(b, p) for b, p in zip(before, model.q_net.gain_head.parameters()))
    obs = model.replay_buffer.sample(4).observations.numpy()
    gains = model.predict_gains(obs)
    assert gains.shape == (4, 6) and np.isfinite(gains).all()
    model.save(tmp_path / "pose.zip")
    loaded = Rainbow.load(tmp_path / "pose.zip")
    assert loaded.q_net.gain_reader == "pose"
    np.testing.assert_allclose(loaded.predict_gains(obs), gains, rtol=1e-6, atol=1e-6)
    # a model with the default reader saves neither option (the same data as before they existed)
    plain = Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, **TINY)
    params = plain.policy._get_constructor_parameters()
    assert "gain_reader" not in params and "gain_pose_cell" not in params


@pytest.mark.parametrize("kwargs, match", [
    ({"gain_reader": "bogus"}, "gain_reader must be one of"),
    ({"gain_reader": "features", "gain_pose_cell": 0.1}, "gain_pose_cell is for gain_reader='pose'"),
    ({"gain_reader": "pose", "gain_pose_cell": -1.0}, "cell"),
])
def test_bad_reader_settings_are_refused(kwargs, match):
    pk = {**POSE_KW["policy_kwargs"], **kwargs}
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, **{**TINY, "policy_kwargs": pk})


def test_the_pose_reader_needs_the_gain_head_and_the_raster():
    with pytest.raises(ValueError, match="aux_gain=True"):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, "policy_kwargs": POSE_KW["policy_kwargs"]})
    no_raster = {**POSE_KW["policy_kwargs"], "features_extractor_kwargs": TINY_EX}
    with pytest.raises(ValueError, match="raster_size > 0"):
        Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, **{**TINY, "policy_kwargs": no_raster})
