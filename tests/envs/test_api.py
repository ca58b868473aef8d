"""The env's gymnasium/SB3 contract: check_env, determinism, masks, peek, info."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import search_coverage_envs
from search_coverage_envs.config import FLOOR, TARGET
from search_coverage_envs.contract import BASE
from search_coverage_envs.search_coverage import SearchCoverageEnv

N_CHANNELS, VALID = BASE.n_channels, BASE.valid

SMALL = {"sensor_resolution": (80, 48)}


@pytest.mark.parametrize("env_id", list(search_coverage_envs.ENV_IDS))
def test_check_env_every_registered_id(env_id):
    env = gym.make(env_id, **SMALL)
    gym_check_env(env.unwrapped, skip_render_check=False)
    sb3_check_env(env.unwrapped, warn=True)


def test_registration_is_idempotent():
    n = len(gym.registry)
    search_coverage_envs.register_envs()
    import importlib

    importlib.reload(search_coverage_envs)
    assert len(gym.registry) == n


def _rollout(seed, n=40):
    env = SearchCoverageEnv(**SMALL)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        a = rng.choice(np.flatnonzero(env.action_masks()))
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return np.stack(out)


def test_same_seed_same_observations_in_separate_envs():
    a, b = _rollout(3), _rollout(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, _rollout(4))


def test_action_masks_agree_with_step_legality(rng):
    env = SearchCoverageEnv(scene="clutter", **SMALL)
    checked = 0
    for episode in range(12):
        env.reset(seed=episode)
        for _ in range(20):
            mask = env.action_masks()
            assert mask.shape == (6,) and mask.dtype == bool
            assert mask[4] and mask[5]  # rotations are always legal
            state = env.pose
            for a in range(6):
                probe = SearchCoverageEnv(scene="clutter", **SMALL)
                probe.reset(seed=episode, options={"pose": state, "targets": env.layout.targets,
                                                   "obstacles": env.layout.obstacles})
                _, _, term, _, info = probe.step(a)
                assert info["collided"] == (not mask[a]) == term
                checked += 1
            env.step(rng.choice(np.flatnonzero(mask)))
            if env._done:
                break
    assert checked > 500


def test_peek_equals_step_reward_for_every_action():
    env = SearchCoverageEnv(**SMALL)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(30):
        peeks = [env.peek(a) for a in range(6)]
        for a in range(6):
            twin = SearchCoverageEnv(**SMALL)
            twin.reset(seed=5, options={"pose": env.pose, "targets": env.layout.targets})
            # Replay the history so that the twin's map matches.
            for p in env.trajectory[1:]:
                twin.map.insert(*twin.view.scan(p))
            _, r, _, _, _ = twin.step(a)
            assert r == peeks[a], (a, r, peeks[a])
        env.step(rng.choice(np.flatnonzero(env.action_masks())))


def test_peek_with_noise_equals_step():
    env = SearchCoverageEnv(depth_noise=0.02, dropout=0.1, **SMALL)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(15):
        a = int(rng.choice(np.flatnonzero(env.action_masks())))
        expected = env.peek(a)
        assert env.peek(a) == expected  # peek changes nothing, the noise draw included
        _, r, *_ = env.step(a)
        assert r == expected


@pytest.mark.parametrize("noise", [{}, {"depth_noise": 0.02, "dropout": 0.1}], ids=["exact", "noisy"])
def test_peeking_before_each_step_changes_no_observation_or_reward(noise):
    """The step after a peek reuses the peeked pose's scan: the episode must be the one an env
    that never peeks plays, over a reset too (where an old layout's scans must not be reused)."""
    plain, peeking = SearchCoverageEnv(**noise, **SMALL), SearchCoverageEnv(**noise, **SMALL)
    rng = np.random.default_rng(3)
    options = None
    for episode in range(2):
        a_obs, _ = plain.reset(seed=10 + episode, options=options)
        b_obs, _ = peeking.reset(seed=10 + episode, options=options)
        np.testing.assert_array_equal(a_obs, b_obs)
        for _ in range(12):
            a = int(rng.choice(np.flatnonzero(plain.action_masks())))
            peeks = [peeking.peek(b) for b in range(6)]
            a_obs, ra, *_ = plain.step(a)
            b_obs, rb, *_ = peeking.step(a)
            assert ra == rb == peeks[a]
            np.testing.assert_array_equal(a_obs, b_obs)
        for b in range(6):  # peeks left in the memo when the episode ends, the turns among them
            peeking.peek(b)
        x, y, heading = peeking.pose
        options = {"pose": (x, y, (heading + 1) % 4)}  # a peeked pose, in the next episode's layout


class _NoMemo(SearchCoverageEnv):
    """The reference: every scan cast afresh, nothing remembered."""

    def _scan(self, pose):
        return self.view.scan(pose, self._scan_rng())


class _CountingScans(SearchCoverageEnv):
    def _scan(self, pose):
        before = self._peek_memo.get(pose)
        scan = super()._scan(pose)
        if before is None:
            self.cast.append(pose)
        return scan


@pytest.mark.parametrize("noise", [{}, {"depth_noise": 0.02, "dropout": 0.1}], ids=["exact", "noisy"])
def test_remembered_scans_play_the_episode_an_env_that_casts_every_scan_plays(noise):
    """Noiseless, a pose's scan is kept for the layout: an episode that revisits poses and peeks
    around them must match, step by step, the env that casts every scan afresh; each pose is cast
    once per layout, and a new layout casts again."""
    ref, env = _NoMemo(**noise, **SMALL), _CountingScans(**noise, **SMALL)
    env.cast = []
    rng = np.random.default_rng(5)
    options = None
    for episode in range(2):
        a_obs, _ = ref.reset(seed=20 + episode, options=options)
        env.cast.clear()
        b_obs, _ = env.reset(seed=20 + episode, options=options)
        assert env.cast == [env.pose]  # the start is cast, in the second layout too (where it was seen)
        np.testing.assert_array_equal(a_obs, b_obs)
        visited, a = [env.pose], 0
        for t in range(40):
            legal = np.flatnonzero(ref.action_masks())
            assert [ref.peek(int(b)) for b in legal] == [env.peek(int(b)) for b in legal]
            # back and forth: turns and moves that return to poses already scanned
            a = int(rng.choice(legal)) if t % 2 == 0 else int({0: 1, 1: 0, 2: 3, 3: 2, 4: 5, 5: 4}[a])
            if not ref.action_masks()[a]:
                a = int(legal[0])
            a_obs, ra, *_ = ref.step(a)
            b_obs, rb, *_ = env.step(a)
            assert ra == rb
            np.testing.assert_array_equal(a_obs, b_obs)
            visited.append(env.pose)
        assert len(set(visited)) < len(visited)  # the episode came back to some poses
        if noise:
            assert len(env.cast) > len(set(env.cast))  # new noise each step: a pose is cast again
        else:
            assert len(env.cast) == len(set(env.cast))  # each pose once for the layout
        options = {"pose": env.pose}  # the next layout starts where this one ended


def test_reward_is_the_difference_of_info_counts(rng):
    env = SearchCoverageEnv(**SMALL)
    _, info = env.reset(seed=0)
    for _ in range(60):
        _, r, term, trunc, new = env.step(rng.choice(np.flatnonzero(env.action_masks())))
        gained = (new["targets_found"] - info["targets_found"]) + (new["floor_found"] - info["floor_found"])
        assert r == gained
        info = new
        if term or trunc:
            break


def test_collision_terminates_with_collision_reward():
    env = SearchCoverageEnv(collision_reward=-3.0, **SMALL)
    env.reset(seed=0, options={"pose": (1, 1, 2)})  # facing the west wall
    obs, r, term, trunc, info = env.step(0)
    assert term and not trunc and info["collided"] and r == -3.0 and info["pose"] == (1, 1, 2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(4)


def test_truncation_after_max_episode_steps():
    env = SearchCoverageEnv(max_episode_steps=7, **SMALL)
    env.reset(seed=0)
    for t in range(7):
        _, _, term, trunc, _ = env.step(4)
        assert not term
        assert trunc == (t == 6)


def test_invariants_over_long_random_rollouts(rng):
    for kwargs in ({}, {"scene": "clutter"}, {"scene": "multi_room", "n_targets": 3, "max_points": 1024},
                   {"max_points": 200}):
        env = SearchCoverageEnv(**SMALL, **kwargs)
        obs, info = env.reset(seed=1)
        for _ in range(150):
            assert np.isfinite(obs).all() and obs.dtype == np.float32
            assert env.observation_space.contains(obs)
            valid = obs[:, VALID] == 1
            n = int(valid.sum())
            assert valid[:n].all() and not valid[n:].any(), "valid rows first, then padding"
            assert n - 1 == info["n_points"] <= env.config.map.max_points
            np.testing.assert_array_equal(obs[n:], 0.0)
            onehot = obs[:n, 5:10]
            assert ((onehot == 0) | (onehot == 1)).all() and (onehot.sum(1) == 1).all()
            assert onehot[0, 0] == 1 and onehot[1:, 0].sum() == 0
            a = rng.choice(np.flatnonzero(env.action_masks()))
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                obs, info = env.reset()


def test_observation_rows_are_in_farthest_point_order():
    env = SearchCoverageEnv(**SMALL)
    obs, _ = env.reset(seed=0)
    for a in (0, 4, 0, 0, 5, 1):
        if env.action_masks()[a]:
            obs, *_ = env.step(a)
    n = int(obs[:, VALID].sum())
    xyz = obs[:n, :3].astype(np.float64)
    d = np.full(n, np.inf)
    for k in range(n - 1):
        d = np.minimum(d, ((xyz - xyz[k]) ** 2).sum(1))
        d[: k + 1] = -1
        # The next row is (one of) the farthest from all rows before it.
        assert d[k + 1] >= d.max() - 1e-6


def test_first_target_step_and_info_keys():
    env = SearchCoverageEnv(**SMALL)
    _, info = env.reset(seed=0, options={"targets": [(6, 6), (3, 8)], "pose": (6, 2, 1)})
    assert set(info) >= {"targets_found", "floor_found", "walls_found", "n_points", "dropped_points",
                         "collided", "pose", "first_target_step"}
    # Facing +y from (6, 2), the target at (6, 6) is 4 cells ahead and in view at reset.
    assert info["targets_found"] > 0 and info["first_target_step"] == 0


def test_reset_options_fix_the_layout():
    env = SearchCoverageEnv(**SMALL)
    env.reset(seed=0, options={"targets": [(4, 4), (8, 8)], "pose": (2, 2, 3)})
    np.testing.assert_array_equal(env.layout.targets, [(4, 4), (8, 8)])
    assert env.pose == (2, 2, 3)


def test_rgb_array_render():
    env = SearchCoverageEnv(render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    env.step(4)
    img = env.render()
    assert img.shape == (13 * 32, 13 * 32, 3) and img.dtype == np.uint8
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 5


def test_counts_are_voxel_counts_of_classes():
    env = SearchCoverageEnv(**SMALL)
    _, info = env.reset(seed=0)
    pts, cls, _ = env.map.export(env.map.n_voxels)
    assert (cls == FLOOR).sum() == info["floor_found"] and (cls == TARGET).sum() == info["targets_found"]
    assert env.observation_space.shape == (513, N_CHANNELS)


def test_gym_make_max_episode_steps_reaches_the_env():
    """Regression: gym.make keeps max_episode_steps for its TimeLimit, so episodes were cut at 65."""
    env = gym.make("SearchCoverage-v0", max_episode_steps=70, **SMALL)
    env.reset(seed=0)
    for t in range(70):
        _, _, term, trunc, _ = env.step(4)
        assert trunc == (t == 69) and not term


def test_static_view_cache_is_one_table_per_configuration_and_bounded():
    from search_coverage_envs.view import STATIC_VIEWS, StaticViewCache

    a = SearchCoverageEnv(sensor_resolution=(40, 24))
    b = SearchCoverageEnv(sensor_resolution=(40, 24))
    c = SearchCoverageEnv(sensor_resolution=(40, 26))
    assert a.view._static_views is b.view._static_views
    assert a.view._static_views is not c.view._static_views
    small = StaticViewCache(max_configs=2)
    t1, t2 = small.table(("one",)), small.table(("two",))
    small.table(("one",))  # used again: "two" is now the oldest
    small.table(("three",))
    assert len(small) == 2 and small.table(("one",)) is t1 and small.table(("two",)) is not t2
    assert len(STATIC_VIEWS) <= STATIC_VIEWS.max_configs


def test_env_card_in_docs_matches_the_envs_docstring():
    import os
    import subprocess
    import sys

    script = os.path.join(os.path.dirname(__file__), "..", "..", "scripts", "gen_env_docs.py")
    subprocess.run([sys.executable, script, "--check"], check=True, timeout=120)
