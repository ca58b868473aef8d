"""PointCloudReplayBuffer: n-step against hand-computed returns, PER statistics, side store, codec."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer

from sb3_pointcloud.buffers import ObsCodec, PointCloudReplayBuffer, SumTree, n_step_returns
from search_coverage_envs.contract import ALL_LAYOUTS
from search_coverage_envs.search_coverage import SearchCoverageEnv

SPACE = spaces.Box(-1, 1, (9, 11), np.float32)
ACT = spaces.Discrete(6)


def _obs(v: float) -> np.ndarray:
    """A valid observation whose agent x-coordinate tags it."""
    o = np.zeros((1, 9, 11), np.float32)
    o[0, 0, 0] = v
    o[0, 0, 5] = 1
    o[0, 0, 10] = 1
    return o


def _fill(buf, rewards, dones, timeouts=None):
    timeouts = timeouts or [False] * len(rewards)
    for t, (r, d, to) in enumerate(zip(rewards, dones, timeouts)):
        buf.add(_obs(t / 100), _obs((t + 1) / 100), np.array([t % 6]), np.array([r]), np.array([d or to]),
                [{"TimeLimit.truncated": to}])


def test_n_step_returns_match_hand_computed_with_illegal_interleaved():
    g = 0.9
    buf = PointCloudReplayBuffer(50, SPACE, ACT, device="cpu", n_steps=3, gamma=g)
    # Episode 1: rewards 1, 2, 4, 8 then done. Illegal proposals are stored between steps.
    for t, r in enumerate([1.0, 2.0, 4.0, 8.0]):
        _fill_one(buf, t, r, done=(t == 3))
        buf.add_illegal(_obs(0.5), 3, 0.0)
    # Episode 2: rewards 16, 32, truncated (timeout) at its second step.
    _fill_one(buf, 4, 16.0, done=False)
    _fill_one(buf, 5, 32.0, done=True, timeout=True)
    s = buf._main_samples(np.arange(6), np.zeros(6, np.int64), None, np.ones(6, np.float32))
    nxt, done, ret, disc = s["next_observations"], s["dones"], s["rewards"], s["discounts"]
    expected = [
        (1 + g * 2 + g * g * 4, 0.0, g**3, 3 / 100),  # bootstraps from next_obs of step 2
        (2 + g * 4 + g * g * 8, 1.0, g**3, 4 / 100),  # reaches the done at step 3
        (4 + g * 8, 1.0, g**2, 4 / 100),
        (8.0, 1.0, g, 4 / 100),
        (16 + g * 32, 0.0, g**2, 6 / 100),  # a timeout is not a terminal: it bootstraps
        (32.0, 0.0, g, 6 / 100),  # the newest transition: nothing past it is used
    ]
    for i, (r, d, k, nx) in enumerate(expected):
        assert ret[i] == pytest.approx(r, rel=1e-6), i
        assert done[i] == d and disc[i] == pytest.approx(k) and nxt[i, 0, 0] == pytest.approx(nx, abs=1e-4), i
    assert buf.side_count() == 4


def _fill_one(buf, t, r, done, timeout=False):
    buf.add(_obs(t / 100), _obs((t + 1) / 100), np.array([t % 6]), np.array([r]), np.array([done]),
            [{"TimeLimit.truncated": timeout}])


def test_side_samples_are_terminal_self_loops_mixed_by_counts():
    buf = PointCloudReplayBuffer(100, SPACE, ACT, device="cpu", n_steps=3)
    _fill(buf, [1.0] * 30, [False] * 30)
    for _ in range(10):
        buf.add_illegal(_obs(0.77), 4, -1.0)
    np.random.seed(0)
    n_side, n_total = 0, 0
    for _ in range(200):
        s = buf.sample(32)
        side = s.indices < 0
        n_side += side.sum()
        n_total += len(side)
        assert (s.dones[th.as_tensor(side)] == 1).all()
        assert (s.actions[th.as_tensor(side)] == 4).all() and (s.rewards[th.as_tensor(side)] == -1).all()
        np.testing.assert_array_equal(s.observations[side].numpy(), s.next_observations[side].numpy())
    assert n_side / n_total == pytest.approx(10 / 40, abs=0.02)


def test_per_draws_in_proportion_to_priority_alpha():
    alpha = 0.6
    buf = PointCloudReplayBuffer(64, SPACE, ACT, device="cpu", n_steps=1, prioritized=True, alpha=alpha, beta=0.5)
    _fill(buf, [0.0] * 8, [False] * 8)
    pr = np.array([1, 2, 3, 4, 5, 6, 7, 8], dtype=np.float64)
    buf.update_priorities(np.arange(8), pr - buf.per.eps)
    np.random.seed(1)
    counts = np.zeros(8)
    for _ in range(3000):
        slots, _ = buf._draw(16)
        counts += np.bincount(slots, minlength=64)[:8]
    p = pr**alpha / (pr**alpha).sum()
    freq = counts / counts.sum()
    # 48,000 draws: the standard error of each frequency is below 0.002.
    np.testing.assert_allclose(freq, p, atol=0.006)
    slots, w = buf._draw(8)
    expected = (8 * (pr[slots] ** alpha / (pr**alpha).sum())) ** (-0.5)
    np.testing.assert_allclose(w, expected / expected.max(), rtol=1e-5)


def test_per_new_transitions_get_the_max_priority_and_beta_anneals():
    buf = PointCloudReplayBuffer(16, SPACE, ACT, device="cpu", n_steps=1, prioritized=True, alpha=1.0)
    _fill(buf, [0.0] * 2, [False] * 2)
    buf.update_priorities(np.array([0]), np.array([5.0]))
    _fill(buf, [0.0], [False])
    assert buf.per.tree.get(np.array([2]))[0] == pytest.approx(5.0 + buf.per.eps)
    buf.set_progress(0.5)
    assert buf.beta == pytest.approx(0.7)


def test_sum_tree_find_against_cumsum(rng):
    tree = SumTree(37)
    vals = rng.random(37)
    tree.set(np.arange(37), vals)
    assert tree.total == pytest.approx(vals.sum())
    mass = rng.random(500) * vals.sum()
    np.testing.assert_array_equal(tree.find(mass), np.searchsorted(np.cumsum(vals), mass, side="right"))


def test_codec_round_trip_on_env_observations(rng):
    env = SearchCoverageEnv(sensor_resolution=(80, 48))
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_ = env.step(rng.choice(np.flatnonzero(env.action_masks())))
    codec = ObsCodec(env.observation_space)
    back = codec.decode(codec.encode(obs[None]))[0]
    np.testing.assert_allclose(back, obs, atol=1.0 / 32767)
    np.testing.assert_array_equal(back[:, 5:], obs[:, 5:])


def test_compact_storage_fits_a_million_transitions_in_8_gb():
    env = SearchCoverageEnv(sensor_resolution=(8, 6))
    buf = PointCloudReplayBuffer(1000, env.observation_space, env.action_space, device="cpu")
    assert buf.nbytes_per_transition() * 1_000_000 < 8e9
    plain = 2 * int(np.prod(env.observation_space.shape)) * 4
    assert buf.nbytes_per_transition() < plain / 5


def test_bad_arguments():
    with pytest.raises(ValueError, match="compress=True needs"):
        PointCloudReplayBuffer(10, spaces.Box(-1, 1, (4, 3)), ACT, device="cpu", compress=True)
    with pytest.raises(ValueError, match="n_steps"):
        PointCloudReplayBuffer(10, SPACE, ACT, device="cpu", n_steps=0)
    with pytest.raises(ValueError, match="Discrete"):
        PointCloudReplayBuffer(10, SPACE, spaces.Box(-1, 1, (2,)), device="cpu")


@pytest.mark.parametrize("fraction", [0.0, 0.5])
def test_side_fraction_fixes_the_share_of_side_samples(fraction):
    buf = PointCloudReplayBuffer(100, SPACE, ACT, device="cpu", n_steps=1, side_fraction=fraction)
    _fill(buf, [1.0] * 40, [False] * 40)
    for _ in range(2):
        buf.add_illegal(_obs(0.3), 1, 0.0)
    np.random.seed(0)
    share = np.mean([(buf.sample(32).indices < 0).mean() for _ in range(200)])
    assert share == pytest.approx(fraction, abs=0.02)
    with pytest.raises(ValueError, match="side_fraction"):
        PointCloudReplayBuffer(10, SPACE, ACT, device="cpu", side_fraction=1.5)


def test_n_step_part_matches_sb3_nstep_replay_buffer_on_plain_observations(rng):
    space = spaces.Box(-10, 10, (4,), np.float32)
    ours = PointCloudReplayBuffer(64, space, ACT, device="cpu", n_steps=3, gamma=0.9, compress=False)
    ref = NStepReplayBuffer(64, space, ACT, device="cpu", n_steps=3, gamma=0.9)
    for _ in range(100):  # wraps around the ring
        o, o2 = rng.normal(size=(1, 4)).astype(np.float32), rng.normal(size=(1, 4)).astype(np.float32)
        a, r = rng.integers(6, size=1), rng.normal(size=1).astype(np.float32)
        timeout = bool(rng.random() < 0.1)
        done = np.array([timeout or rng.random() < 0.15])
        infos = [{"TimeLimit.truncated": timeout}]
        ours.add(o, o2, a, r, done, infos)
        ref.add(o, o2, a, r, done, infos)
    rows = np.arange(64)
    mine, theirs = ours._get_samples(rows), ref._get_samples(rows)
    for field in ("observations", "actions", "next_observations", "dones", "rewards", "discounts"):
        np.testing.assert_allclose(getattr(mine, field).numpy(), getattr(theirs, field).numpy(), rtol=1e-5, atol=1e-6,
                                   err_msg=field)


def test_n_step_returns_alone_on_a_hand_built_ring():
    rewards = np.array([[1.0], [2.0], [4.0], [8.0]], np.float32)
    dones = np.array([[0.0], [1.0], [0.0], [0.0]], np.float32)
    end, ret, final_done, disc = n_step_returns(rewards, dones, np.zeros_like(dones), np.array([0, 2]),
                                                np.zeros(2, np.int64), newest=3, n=3, gamma=0.5)
    np.testing.assert_array_equal(end, [1, 3])
    np.testing.assert_allclose(ret, [1 + 0.5 * 2, 4 + 0.5 * 8])  # cut at the done; at the newest row
    np.testing.assert_array_equal(final_done, [1.0, 0.0])
    np.testing.assert_allclose(disc, [0.25, 0.25])


def test_next_action_mask_is_stored_packed_and_follows_the_n_step_end():
    buf = PointCloudReplayBuffer(20, SPACE, ACT, device="cpu", n_steps=3)
    masks = [np.array([1, 0, 1, 1, 0, 1], np.int8), np.array([0, 1, 1, 0, 1, 1], np.int8),
             np.array([1, 1, 0, 0, 0, 1], np.int8)]
    for t, m in enumerate(masks):
        buf.add(_obs(t / 100), _obs((t + 1) / 100), np.array([0]), np.array([1.0]), np.array([t == 2]),
                [{"action_mask": m}])
    s = buf._main_samples(np.arange(3), np.zeros(3, np.int64), None, np.ones(3, np.float32))
    # Every sample reaches the done at step 2: its bootstrap mask is that step's next mask.
    np.testing.assert_array_equal(s["next_action_masks"], np.stack([masks[2]] * 3).astype(bool))
    assert buf.next_masks.dtype == np.uint8 and buf.next_masks.shape[-1] == 1  # one byte per transition
    buf.add(_obs(0.1), _obs(0.2), np.array([0]), np.array([0.0]), np.array([False]), [{}])
    s = buf._main_samples(np.array([3]), np.zeros(1, np.int64), None, np.ones(1, np.float32))
    assert s["next_action_masks"].all()  # no mask in the info: every action legal


@pytest.mark.parametrize("layout", ALL_LAYOUTS,
                         ids=lambda lay: f"trail={lay.trail}-time={lay.time_feature}-frontier={lay.frontier}")
def test_codec_round_trip_on_every_layout(layout, rng):
    env = SearchCoverageEnv(sensor_resolution=(80, 48), trail=layout.trail, time_feature=layout.time_feature,
                            frontier=layout.frontier, max_episode_steps=50)
    obs, _ = env.reset(seed=1)
    for _ in range(15):
        obs, *_ = env.step(rng.choice(np.flatnonzero(env.action_masks())))
    codec = ObsCodec(env.observation_space)
    assert codec.layout == layout
    back = codec.decode(codec.encode(obs[None]))[0]
    np.testing.assert_allclose(back, obs, atol=1.0 / 32767)
    np.testing.assert_array_equal(back[:, layout.onehot], obs[:, layout.onehot])


# ----------------------------------------------------------------------------- kept neighbours
def _point_model(**kw):
    from sb3_pointcloud import Rainbow
    from sb3_pointcloud.presets import TINY_EXTRACTOR, tiny_vec_env

    return Rainbow("PointCloudPolicy", tiny_vec_env(), buffer_size=500, learning_starts=50, seed=0,
                   policy_kwargs={"features_extractor_kwargs": TINY_EXTRACTOR}, **kw)


def test_the_buffer_keeps_the_neighbours_that_a_batch_finds():
    """Each stored observation's first-block neighbours, found in the batch that first sampled
    it, are those that a forward finds for it inside any later batch (an independent recount:
    the block's own kNN on that batch)."""
    model = _point_model()
    model.learn(120)
    buf = model.replay_buffer
    for _ in range(20):
        buf.sample(16)
    assert buf.obs_known.sum() > 16 and buf.next_known.sum() > 16
    data = buf.sample(64)
    assert data.neighbours is not None and data.next_neighbours is not None
    ex = model.q_net.features_extractor
    for obs, kept in ((data.observations, data.neighbours), (data.next_observations, data.next_neighbours)):
        trimmed, mask, _ = ex._trim(obs)
        c_idx, c_mask, nb, _ = ex.blocks[0].groups(ex._geometry(trimmed), mask, True)
        s = nb.shape[1]
        valid = c_mask[..., None].expand_as(nb)
        assert th.equal(kept[:, :s][valid], nb[valid])


def test_kept_neighbours_leave_the_forward_unchanged():
    model = _point_model()
    model.learn(120)
    model.policy.set_training_mode(False)
    data = model.replay_buffer.sample(16)
    with th.no_grad():
        found = model.q_net(data.observations)
        with model.policy.shared_neighbours():
            model.policy.give_neighbours(data)
            kept = model.q_net(data.observations)
    assert th.equal(found, kept)


def test_a_pickled_buffer_drops_the_policy_and_keeps_the_neighbours(tmp_path):
    model = _point_model()
    model.learn(80)
    model.save_replay_buffer(tmp_path / "rb.pkl")
    model.load_replay_buffer(tmp_path / "rb.pkl")
    buf = model.replay_buffer
    assert buf.neighbour_fn is not None  # the model gave it back
    assert buf.obs_known.any()  # kept through the pickle
    assert buf.__getstate__()["neighbour_fn"] is None


def test_a_slot_written_again_forgets_its_neighbours():
    model = _point_model()
    model.learn(80)
    buf = model.replay_buffer
    buf.sample(32)
    slot = int(np.flatnonzero(buf.obs_known[:, 0])[0])
    buf.pos = slot
    obs = np.zeros((1, *buf.observation_space.shape), np.float32)
    buf.add(obs, obs, np.array([0]), np.array([0.0]), np.array([False]), [{}])
    assert not buf.obs_known[slot, 0] and not buf.next_known[slot, 0]


def test_a_buffer_from_before_the_neighbours_loads_and_samples_without_them():
    model = _point_model()
    model.learn(80)
    buf = model.replay_buffer
    old = {k: v for k, v in buf.__dict__.items()
           if k not in ("neighbour_fn", "obs_neighbours", "next_neighbours", "obs_known", "next_known")}
    fresh = type(buf).__new__(type(buf))
    fresh.__setstate__(old)
    assert fresh.sample(8).neighbours is None  # no fn: nothing kept, the forwards find them
    fresh.set_neighbour_fn(model.policy.neighbour_fn())
    assert fresh.sample(8).neighbours is not None


def test_a_bad_neighbour_fn_is_refused():
    model = _point_model()
    with pytest.raises(TypeError, match="neighbour_fn must be callable"):
        model.replay_buffer.set_neighbour_fn(3)
