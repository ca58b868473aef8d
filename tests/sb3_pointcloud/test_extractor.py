"""The extractor: shapes, invariances, FPS prefix, gradients."""

import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_pointcloud import PAPER_ARCHS, PointCloudExtractor
from search_coverage_envs.contract import ACTION_NAMES, scale
from search_coverage_envs.search_coverage import SearchCoverageEnv


@pytest.fixture(scope="module")
def env_obs():
    """A batch of real observations from short random walks."""
    env = SearchCoverageEnv(sensor_resolution=(80, 48))
    out = []
    rng = np.random.default_rng(0)
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        for _ in range(8 + 4 * seed):
            obs, *_ = env.step(rng.choice(np.flatnonzero(env.action_masks())))
        out.append(obs)
    return env.observation_space, th.as_tensor(np.stack(out))


def _small(space, arch, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return PointCloudExtractor(space, arch=arch, **kw)


@pytest.mark.parametrize("arch", PAPER_ARCHS)
def test_output_shape_for_every_paper_arch(env_obs, arch):
    space, obs = env_obs
    ex = _small(space, arch, k=8)
    out = ex(obs)
    assert out.shape == (4, ex.features_dim) and th.isfinite(out).all()


def _shuffle_valid(obs, rng):
    out = obs.clone()
    for b in range(len(obs)):
        n = int(obs[b, :, -1].sum())
        perm = 1 + th.as_tensor(rng.permutation(n - 1))
        out[b, 1:n] = obs[b, perm]
    return out


@pytest.mark.parametrize("arch", ["Cs64s32h4", "Ss64s32h2", "Ss0s0h8"])
def test_permutation_and_padding_invariance_when_fps_is_computed(env_obs, arch, rng):
    space, obs = env_obs
    th.manual_seed(0)
    ex = _small(space, arch, k=8, fps_ordered=False).eval()
    with th.no_grad():
        ref = ex(obs)
        np.testing.assert_allclose(ex(_shuffle_valid(obs, rng)).numpy(), ref.numpy(), atol=1e-5)
        padded = th.cat([obs, th.zeros(len(obs), 37, obs.shape[2])], dim=1)
        np.testing.assert_allclose(ex(padded).numpy(), ref.numpy(), atol=1e-5)


def test_fps_prefix_equals_computed_fps_on_env_observations(env_obs):
    space, obs = env_obs
    th.manual_seed(0)
    a = _small(space, "Cs64s32h4", k=8, fps_ordered=True).eval()
    b = _small(space, "Cs64s32h4", k=8, fps_ordered=False).eval()
    b.load_state_dict(a.state_dict())
    with th.no_grad():
        np.testing.assert_allclose(a(obs).numpy(), b(obs).numpy(), atol=1e-5)


def test_gradients_reach_every_parameter(env_obs):
    space, obs = env_obs
    ex = _small(space, "Cs64s32h4", k=8)
    ex(obs).square().sum().backward()
    for name, p in ex.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("arch", ["Cs64s32h4", "Ss64s32h1"])
def test_fused_blocks_give_the_plain_autograd_numbers(env_obs, arch):
    """GroupedMaxMLP against the same blocks through plain autograd (``fused = False``), in float64
    (in float32, bias-before-max and bias-after-max round differently, which moves a few ties)."""
    space, obs = env_obs
    th.manual_seed(0)
    ex, obs = _small(space, arch, k=8).double(), obs.double()
    results = []
    for fused in (True, False):
        for block in ex.blocks:
            block.fused = fused
        ex.zero_grad()
        out = ex(obs)
        out.square().sum().backward()
        results.append((out.detach(), {n: p.grad.clone() for n, p in ex.named_parameters()}))
    (out_a, grads_a), (out_b, grads_b) = results
    th.testing.assert_close(out_a, out_b, rtol=0, atol=1e-10)
    for name in grads_a:
        th.testing.assert_close(grads_a[name], grads_b[name], rtol=0, atol=1e-10, msg=name)


def test_no_batchnorm_anywhere(env_obs):
    ex = _small(env_obs[0], "Cs256s128h8")
    assert not any(isinstance(m, th.nn.modules.batchnorm._BatchNorm) for m in ex.modules())


def test_bf16_autocast_gives_float32_features_close_to_fp32(env_obs):
    space, obs = env_obs
    th.manual_seed(0)
    a = _small(space, "Cs64s32h4", k=8).eval()
    b = _small(space, "Cs64s32h4", k=8, bf16=True).eval()
    b.load_state_dict(a.state_dict())
    with th.no_grad():
        fa, fb = a(obs), b(obs)
    assert fb.dtype == th.float32
    assert (fa - fb).abs().max() < 0.05 * fa.abs().max()


def test_bad_observation_space_is_reported():
    with pytest.raises(ValueError, match="observation_space must be a Box"):
        PointCloudExtractor(spaces.Box(-1, 1, (10,)), arch="Cs4h1")


def test_agent_frame_hand_computed():
    from sb3_pointcloud.extractor import _to_agent_frame

    obs = th.zeros(1, 3, 11)
    obs[0, 0, :5] = th.tensor([1.0, 2.0, 0.5, 0.0, 1.0])  # agent at (1, 2), heading +y
    obs[0, 1, :3] = th.tensor([1.0, 3.0, 0.0])  # one ahead, 0.5 below the sensor
    obs[0, 2, :3] = th.tensor([0.0, 2.0, 0.5])  # one to the left (-x when facing +y)
    inp, ego = _to_agent_frame(obs)
    assert th.allclose(ego[0], th.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, -0.5], [0.0, 1.0, 0.0]]), atol=1e-6)
    assert th.equal(inp[0, 0], obs[0, 0]), "the agent row keeps its world pose"
    assert th.equal(inp[0, 1:, :3], ego[0, 1:]) and th.equal(inp[..., 3:], obs[..., 3:])


def test_agent_frame_matches_the_envs_moves():
    """After the env's "forward", every old point is one cell nearer along the agent's x; after
    "rotate_ccw" (a quarter turn to the left), what was on the left is ahead."""
    from sb3_pointcloud.extractor import _to_agent_frame

    env = SearchCoverageEnv(sensor_resolution=(80, 48))
    env.reset(seed=3)
    cell = 1.0 / scale(env.grid_shape)  # one cell in observation units
    for action, shift in ((0, lambda e: e - th.tensor([cell, 0.0, 0.0])), (5, lambda e: e[:, [1, 0, 2]] * th.tensor([1.0, -1.0, 1.0]))):
        while not env.action_masks()[action]:
            env.step(4)
        before = th.as_tensor(env._observation())[None]
        env.step(action)
        after = th.as_tensor(env._observation())[None]
        world = {tuple(np.round(r[:3].numpy(), 5)): i for i, r in enumerate(after[0, 1:]) if r[-1] > 0}
        ego_b, ego_a = _to_agent_frame(before)[1][0], _to_agent_frame(after)[1][0]
        rows = [(i, world[k]) for i, r in enumerate(before[0, 1:]) if r[-1] > 0 and (k := tuple(np.round(r[:3].numpy(), 5))) in world]
        assert len(rows) >= 8  # points whose voxel got no new hit keep their coordinates
        b = th.stack([ego_b[1 + i] for i, _ in rows])
        a = th.stack([ego_a[1 + j] for _, j in rows])
        assert th.allclose(shift(b), a, atol=1e-5), ACTION_NAMES[action]




def test_egocentric_extractor_runs_and_learns_its_gradients(env_obs):
    space, obs = env_obs
    ex = _small(space, "Cs32h4", k=8, embed_dim=16, block_dims=(32,), attn_dim=32, egocentric=True)
    ex(obs).sum().backward()
    assert all(p.grad is not None for p in ex.parameters())


def test_raster_grid_counts_the_envs_cells_in_the_agents_frame():
    """The grid, read against the env's own map: with the agent facing +x (heading 0), the cell
    at grid (c + dx, c + dy) holds log(1 + the number of points of each class) whose world cell
    is (dx, dy) away from the agent's; after a quarter turn to the left the same points appear
    rotated a quarter turn clockwise in the grid (the frame's orientation against the env's
    moves: test_agent_frame_matches_the_envs_moves)."""
    from sb3_pointcloud.extractor import _to_agent_frame
    from search_coverage_envs.contract import ObsLayout, to_world

    env = SearchCoverageEnv(sensor_resolution=(80, 48), trail=True)
    env.reset(seed=5)
    for a in (0, 0, 5, 0):
        if env.action_masks()[a]:
            env.step(a)
    while env.pose[2] != 0:
        env.step(5)
    obs = th.as_tensor(env._observation())[None]
    layout = ObsLayout.from_n_channels(obs.shape[-1])
    g = 2 * env.grid_shape[0] + 1  # one grid cell per world cell, the agent's cell at the centre
    ex = _small(env.observation_space, "Cs16h2", k=8, embed_dim=16, block_dims=(16,), attn_dim=16,
                raster_size=g, raster_extent=g / (2 * scale(env.grid_shape)))
    assert ex.features_dim == 2 * 16 + 128
    mask = obs[..., -1] > 0.5
    grid = ex.raster.grid(obs, _to_agent_frame(obs)[1], mask)[0]
    ref = np.zeros(grid.shape)
    pts, cls = layout.world_points(obs[0].numpy(), env.grid_shape)
    agent = np.floor(to_world(obs[0, 0, :3].numpy(), env.grid_shape)[:2])
    centre = g // 2
    for p, k in zip(pts, cls):
        d = np.floor(p[:2]) - agent  # world cells from the agent's (heading 0: the agent's frame)
        ref[k, centre + int(d[0]), centre + int(d[1])] += 1
    np.testing.assert_allclose(grid[: len(layout.classes)].numpy(), np.log1p(ref[: len(layout.classes)]), atol=1e-5)
    assert ref[layout.classes.index("floor")].sum() > 20 and ref[layout.classes.index("trail")].sum() >= 1
    # The same cloud seen facing +y (a quarter turn left): what was on the left is ahead, so
    # the grid turns a quarter clockwise.
    turned = obs.clone()
    turned[0, 0, 3:5] = th.tensor([0.0, 1.0])
    new = ex.raster.grid(turned, _to_agent_frame(turned)[1], mask)[0]
    assert th.allclose(new, th.rot90(grid, k=-1, dims=(1, 2)), atol=1e-6)


def test_raster_branch_learns_and_rejects_bad_settings(env_obs):
    space, obs = env_obs
    ex = _small(space, "Cs16h2", k=8, embed_dim=16, block_dims=(16,), attn_dim=16, raster_size=9, raster_dim=8)
    out = ex(obs)
    assert out.shape == (4, 40) and th.isfinite(out).all()
    out.sum().backward()
    assert all(p.grad is not None for p in ex.raster.parameters())
    for kw, match in (({"raster_size": -1}, "raster_size must be"), ({"raster_size": 9, "raster_dim": 0}, "raster_dim must be"),
                      ({"raster_size": 9, "raster_extent": 0.0}, "raster_extent must be"),
                      ({"raster_size": 2.5}, "raster_size must be")):
        with pytest.raises(ValueError, match=match):
            _small(space, "Cs16h2", k=8, **kw)
    with pytest.raises(ValueError, match="contract"):
        PointCloudExtractor(spaces.Box(-1, 1, (65, 9), dtype=np.float32), arch="Cs16h2", k=8, raster_size=9)


def test_raster_alone_reads_the_grid_and_the_agent_row_only(env_obs, rng):
    """point_net=False: no point network, and features that depend on the cloud only through
    the grid: the order of the rows, padding and the points' heights do not matter (the grid
    holds counts per class over x, y), while moving the points to other cells does."""
    space, obs = env_obs
    th.manual_seed(0)
    ex = _small(space, "Cs16h2", k=8, embed_dim=16, raster_size=9, raster_dim=8, point_net=False).eval()
    assert ex.features_dim == 8 + 16
    assert not hasattr(ex, "blocks") and not hasattr(ex, "attn")
    with th.no_grad():
        ref = ex(obs)
        assert ref.shape == (4, 24) and th.isfinite(ref).all()
        np.testing.assert_allclose(ex(_shuffle_valid(obs, rng)).numpy(), ref.numpy(), atol=1e-5)
        padded = th.cat([obs, th.zeros(len(obs), 37, obs.shape[2])], dim=1)
        np.testing.assert_allclose(ex(padded).numpy(), ref.numpy(), atol=1e-5)
        lifted = obs.clone()
        lifted[:, 1:, 2] = lifted[:, 1:, 2] * 0.5 + 0.1
        np.testing.assert_allclose(ex(lifted).numpy(), ref.numpy(), atol=1e-5)
        moved = obs.clone()
        moved[:, 1:, 0] = -moved[:, 1:, 0]  # the points mirrored in world x: most land in other cells
        assert not th.allclose(ex(moved), ref, atol=1e-4)
    with_points = _small(space, "Cs16h2", k=8, embed_dim=16, block_dims=(16,), attn_dim=16, raster_size=9, raster_dim=8)
    with th.no_grad():
        assert not th.allclose(with_points(lifted)[:, :32], with_points(obs)[:, :32], atol=1e-4)  # the point net reads z
    ex.train()
    ex(obs).sum().backward()
    assert all(p.grad is not None for p in ex.parameters())


def test_raster_alone_needs_the_raster():
    space = spaces.Box(-1, 1, (65, 11), dtype=np.float32)
    with pytest.raises(ValueError, match="point_net=False needs the raster"):
        _small(space, "Cs16h2", k=8, point_net=False)
    with pytest.raises(ValueError, match="point_net must be True or False"):
        _small(space, "Cs16h2", k=8, raster_size=9, point_net="no")
