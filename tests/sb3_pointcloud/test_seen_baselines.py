"""greedy-seen / lookahead-K-seen: the oracle cut down to the objects the observation shows."""

import numpy as np
import pytest

from sb3_pointcloud.baselines import GreedyOracle, GreedySeen, Lookahead, LookaheadSeen, SeenScene, make_baseline
from search_coverage_envs.contract import OBSTACLE, TARGET, ObsLayout
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = {"sensor_resolution": (80, 48), "max_episode_steps": 40}


def _points(env, obs, cid):
    xyz, cls = ObsLayout.of_space(env.observation_space).world_points(obs, env.grid_shape)
    return xyz[cls == cid, :2]


def test_seen_targets_are_the_cells_of_the_target_points():
    """A target cylinder (radius 0.2) and its 0.22-cell voxels sit inside its cell, so the cells of
    the observation's target points name the seen targets without any matching."""
    env = SearchCoverageEnv(scene="clutter", **KW)
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        scene = SeenScene(env)
        for _ in range(25):
            t_idx, o_idx = scene.seen_objects(obs)
            cells = {tuple(c) for c in np.floor(_points(env, obs, TARGET)).astype(int).tolist()}
            assert {tuple(env.layout.targets[i].tolist()) for i in t_idx} == cells
            # obstacles: 0.88-cell voxels may spill into the next cell; each point lies near its object
            pts = _points(env, obs, OBSTACLE)
            if len(pts):
                centres = env.layout.obstacles[o_idx] + 0.5
                d = np.linalg.norm(pts[:, None] - centres[None], axis=2).min(1)
                assert d.max() < 0.3 * np.sqrt(2) + 0.44 * np.sqrt(3)
            checked += len(t_idx) + len(o_idx)
            obs, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
            if term or trunc:
                break
    assert checked > 0


def test_a_lone_obstacle_is_seen_once_any_obstacle_point_shows():
    env = SearchCoverageEnv(scene="clutter", **KW)
    obs, _ = env.reset(seed=0)
    env.reset(seed=0, options={"obstacles": env.layout.obstacles[:1], "targets": env.layout.targets})
    scene = SeenScene(env)
    rng = np.random.default_rng(1)
    for _ in range(40):
        obs = env._observation()
        assert len(scene.seen_objects(obs)[1]) == (len(_points(env, obs, OBSTACLE)) > 0)
        _, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
        if term or trunc:
            break


@pytest.mark.parametrize("scene", ["one_room", "clutter"])
def test_once_every_object_is_seen_the_twin_peeks_as_the_env(scene):
    """The twin, rebuilt and stepped along the trajectory, holds the env's map once its scene is
    the env's: every peek and peek_path then agrees, and predicting changes nothing in the env."""
    env = SearchCoverageEnv(scene=scene, n_targets=2, **({"n_obstacles": 2} if scene == "clutter" else {}), **KW)
    agreed = 0
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        agent = GreedySeen(env)
        for _ in range(40):
            before = (env.pose, env.map.counts.copy(), env.map.n_voxels)
            a, _ = agent.predict(obs)
            assert env.pose == before[0] and env.map.n_voxels == before[2] and (env.map.counts == before[1]).all()
            twin = agent.scene.twin
            t_idx, o_idx = agent.scene.seen_objects(obs)
            assert twin.pose == env.pose and twin.trajectory == env.trajectory
            if len(t_idx) == len(env.layout.targets) and len(o_idx) == len(env.layout.obstacles):
                assert [twin.peek(b) for b in range(6)] == [env.peek(b) for b in range(6)]
                assert twin.peek_path([0, 4, 0]) == env.peek_path([0, 4, 0])
                assert int(a) == int(GreedyOracle(env).predict(obs)[0])
                agreed += 1
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    assert agreed > 10


def test_an_unseen_target_brings_nothing():
    """Before any target point shows, the twin holds no target: no peek of it gains a target voxel,
    while the env's own peeks do for some layout."""
    env = SearchCoverageEnv(**KW)
    real_gain = 0
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        if len(_points(env, obs, TARGET)):
            continue
        scene = SeenScene(env)
        twin = scene.sync(obs)
        assert len(twin.layout.targets) == 0
        for a in np.flatnonzero(env.action_masks()):
            twin_new = twin.map.class_counts(twin.map.new_keys(twin._peek_scan(twin._next_pose(a))))
            assert twin_new[TARGET] == 0
            real_gain += env.map.class_counts(env.map.new_keys(env._peek_scan(env._next_pose(a))))[TARGET]
    assert real_gain > 0


def test_names_and_legality():
    env = SearchCoverageEnv(scene="clutter", **KW)
    assert isinstance(make_baseline("greedy-seen", env), GreedySeen)
    look = make_baseline("lookahead-2-seen", env)
    assert isinstance(look, LookaheadSeen) and isinstance(look, Lookahead) and look.k == 2
    assert look.name == "lookahead-2-seen" and make_baseline("greedy-seen", env).name == "greedy-seen"
    with pytest.raises(ValueError, match="lookahead needs an integer"):
        make_baseline("lookahead-x-seen", env)
    with pytest.raises(ValueError, match="unknown baseline 'greedy-sen'"):
        make_baseline("greedy-sen", env)
    for name in ("greedy-seen", "lookahead-2-seen"):
        agent = make_baseline(name, env)
        for ep in range(2):
            obs, _ = env.reset(seed=ep)
            agent.reset()
            for _ in range(40 if name == "greedy-seen" else 8):
                a, _ = agent.predict(obs)
                assert env.action_masks()[int(a)]
                obs, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    break
