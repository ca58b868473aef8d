"""The frontier option, and the observation space that names its layout.

The frontier rows are checked against a brute-force reading of the observation's own points:
loop over every background voxel column, call it known if any observed point falls in it, and
list the unknown ones beside a column with a floor point. The env computes them from its map;
the reference sees only what the agent sees."""

import pickle

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import search_coverage_envs  # noqa: F401
from search_coverage_envs.config import MapConfig
from search_coverage_envs.contract import FLOOR, FRONTIER, TRAIL, ObsLayout, to_world
from search_coverage_envs.search_coverage import SearchCoverageEnv
from search_coverage_envs.spaces import PointCloudBox

SMALL = {"sensor_resolution": (80, 48)}
VOX = MapConfig.background_voxel


def _column(xy) -> tuple[int, int]:
    return int(np.floor(xy[0] / VOX)), int(np.floor(xy[1] / VOX))


def _reference_frontier(obs, lay, grid_shape) -> set[tuple[int, int]]:
    """Unknown columns next to observed floor, from the observation's map points alone."""
    pts, cls = lay.world_points(obs, grid_shape)
    mapped = (cls != FRONTIER) & (cls != TRAIL)
    dims = [int(np.floor(e / VOX)) + 1 for e in grid_shape]
    known, floor = set(), set()
    for p, c in zip(pts[mapped], cls[mapped]):
        col = tuple(min(max(v, 0), d - 1) for v, d in zip(_column(p), dims))
        known.add(col)
        if c == FLOOR:
            floor.add(col)
    out = set()
    for i in range(dims[0]):
        for j in range(dims[1]):
            if (i, j) in known:
                continue
            if any((i + di, j + dj) in floor for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))):
                out.add((i, j))
    return out


def _frontier_rows(obs, lay, grid_shape) -> np.ndarray:
    rows = obs[obs[:, lay.class_channel(FRONTIER)] == 1]
    return to_world(rows[:, lay.xyz], grid_shape)


@pytest.mark.parametrize("scene_kw", [{}, {"trail": True}, {"scene": "clutter", "n_obstacles": 3}],
                         ids=["one_room", "with_trail", "clutter"])
def test_frontier_rows_are_the_unknown_columns_next_to_observed_floor(scene_kw):
    env = SearchCoverageEnv(**SMALL, **scene_kw, frontier=True, frontier_points=400, max_points=1024,
                            max_episode_steps=None)
    lay = env.layout_spec
    rng = np.random.default_rng(0)
    checked = 0
    for seed in (2, 3, 7):
        obs, info = env.reset(seed=seed)
        for _ in range(25):
            front = _frontier_rows(obs, lay, env.grid_shape)
            assert (front[:, 2] == 0).all()  # at floor level
            got = {_column(p) for p in front}
            assert len(got) == len(front)  # one point per column, at its centre
            centres = (np.floor(front[:, :2] / VOX) + 0.5) * VOX
            np.testing.assert_allclose(front[:, :2], centres, atol=1e-4)
            assert got == _reference_frontier(obs, lay, env.grid_shape)
            assert info["n_points"] == int(obs[1:, lay.valid].sum())
            checked += len(got)
            obs, _, term, _, info = env.step(rng.choice(np.flatnonzero(env.action_masks())))
            assert not term
    assert checked > 100  # the frontier was there to check


def test_frontier_keeps_the_columns_nearest_the_agent_within_its_reserved_rows():
    kw = {**SMALL, "frontier": True, "max_points": 1024, "max_episode_steps": None}
    capped, full = SearchCoverageEnv(**kw, frontier_points=5), SearchCoverageEnv(**kw, frontier_points=400)
    lay = capped.layout_spec
    for env in (capped, full):
        env.reset(seed=3)
        for a in (5, 0, 0, 4):
            obs, *_ = env.step(a) if env.action_masks()[a] else env.step(4)
    o_cap, o_full = capped._observation(), full._observation()
    few, every = _frontier_rows(o_cap, lay, capped.grid_shape), _frontier_rows(o_full, lay, full.grid_shape)
    assert len(few) == 5 and len(every) > 5
    agent = np.array(capped.pose[:2]) + 0.5
    dist = lambda p: np.hypot(*(p[:, :2] - agent).T)  # noqa: E731
    assert dist(few).max() <= np.sort(dist(every))[4] + 1e-6
    with pytest.raises(ValueError, match="frontier reserves"):
        SearchCoverageEnv(**SMALL, frontier=True, frontier_points=400, max_points=512)
    with pytest.raises(ValueError, match="frontier_points"):
        SearchCoverageEnv(**SMALL, frontier=True, frontier_points=0)
    with pytest.raises(ValueError, match="frontier must be True or False"):
        SearchCoverageEnv(**SMALL, frontier=1)


def test_frontier_reads_the_map_not_the_scene():
    """Two layouts whose first scans see the same points (the targets out of view) give the
    same frontier, whatever lies beyond it."""
    pose = {"pose": (2, 2, 0)}
    a = SearchCoverageEnv(**SMALL, frontier=True)
    b = SearchCoverageEnv(**SMALL, frontier=True)
    oa, _ = a.reset(seed=0, options={**pose, "targets": [(3, 10), (10, 10)]})
    ob, _ = b.reset(seed=0, options={**pose, "targets": [(2, 10), (9, 11)]})
    lay = a.layout_spec
    np.testing.assert_array_equal(oa, ob)
    assert len(_frontier_rows(oa, lay, a.grid_shape)) > 0


def test_the_space_names_its_layout_and_survives_pickling():
    frontier, timed = SearchCoverageEnv(**SMALL, frontier=True), SearchCoverageEnv(**SMALL, time_feature=True,
                                                                                   max_episode_steps=65)
    sf, st = frontier.observation_space, timed.observation_space
    assert sf.shape == st.shape  # the frontier's class and the time feature each add one channel
    assert ObsLayout.of_space(sf) == ObsLayout(frontier=True)
    assert ObsLayout.of_space(st) == ObsLayout(time_feature=True) == ObsLayout.from_shape(st.shape)
    assert sf != st and not sf == st  # told apart by their layouts
    for dumps, loads in ((pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)):
        back = loads(dumps(sf))
        assert isinstance(back, PointCloudBox) and back.layout == sf.layout and back == sf
    plain = spaces.Box(-1.0, 1.0, sf.shape, np.float32)  # a model saved before this space
    assert plain == sf and sf == plain and not plain != sf
    assert ObsLayout.of_space(plain) == ObsLayout(time_feature=True)  # the count's reading
    assert sf != spaces.Box(0.0, 1.0, sf.shape, np.float32)
    made = gym.make("SearchCoverage-v0", **SMALL, frontier=True)  # gymnasium's wrappers keep it
    assert ObsLayout.of_space(made.observation_space) == ObsLayout(frontier=True)
    assert "is_frontier" in repr(sf)
    with pytest.raises(ValueError, match="layout must be an ObsLayout"):
        PointCloudBox("frontier", 10)
    with pytest.raises(ValueError, match="rows must be a positive integer"):
        PointCloudBox(ObsLayout(), 0)
