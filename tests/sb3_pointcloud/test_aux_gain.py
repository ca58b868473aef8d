"""Issue 23's switches past plain TD: the auxiliary gain head (peek / reward labels) and time
limits as terminals. Checked against the env itself: a stored peek label of the action taken
must equal the reward that step then returned, and labels must stay with their observation."""

import os
import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.env_util import make_vec_env
from test_buffers import ACT, SPACE, _obs  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN, Rainbow
from sb3_pointcloud.buffers import PointCloudReplayBuffer
from sb3_pointcloud.presets import TINY_ENV, TINY_EXTRACTOR
from search_coverage_envs.search_coverage import SearchCoverageEnv

TINY_EX = TINY_EXTRACTOR
ENV_KW = TINY_ENV
TINY = {"policy_kwargs": {"features_extractor_kwargs": TINY_EX, "net_arch": [32], "n_atoms": 11, "v_max": 100.0},
        "learning_starts": 30, "buffer_size": 1000, "batch_size": 16, "seed": 0}


def _env(n_envs=2, **kw):
    return make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**{**ENV_KW, **kw})), n_envs=n_envs, seed=0)


def test_peek_labels_of_the_action_taken_equal_the_reward_it_brought():
    model = Rainbow("PointCloudPolicy", _env(), aux_gain_coef=1.0, aux_gain_labels="peek", **TINY)
    model.learn(60)
    buf = model.replay_buffer
    n = buf.pos
    gains, actions, rewards = buf.gains[:n], buf.actions[:n], buf.rewards[:n]  # (T, n_envs, A), (T, n_envs)
    assert not np.isnan(gains).any()
    taken = np.take_along_axis(gains, actions[..., None], axis=-1)[..., 0]
    np.testing.assert_allclose(taken, rewards, rtol=1e-6)  # peek(a) is what step(a) returned
    assert (gains >= 0).all() and (gains.max(axis=-1) >= taken).all()
    assert (gains > 0).sum(axis=-1).max() >= 2  # more than one action is labelled, not just the one taken
    assert "train/aux_gain_loss" in model.logger.name_to_value


def _buffer(labels):
    return PointCloudReplayBuffer(50, SPACE, ACT, device="cpu", n_steps=1, gain_labels=labels)


def test_buffer_keeps_each_label_row_with_its_observation():
    buf = _buffer("peek")
    for t in range(20):
        buf.stage_gains(np.full((1, 6), float(t)))
        buf.add(_obs(t / 100), _obs((t + 1) / 100), np.array([t % 6]), np.array([t + 0.5]), np.array([False]), [{}])
        buf.add_illegal(_obs(0.9), 1, 0.0)
    buf.side_fraction = 0.5
    s = buf.sample(64)
    tag = s.observations[:, 0, 0].numpy()
    main = s.indices >= 0
    np.testing.assert_allclose(s.gains[main].numpy(), np.round(tag[main] * 100)[:, None].repeat(6, 1), atol=1e-3)
    assert th.isnan(s.gains[~main]).all() and (~main).any()  # side samples carry no label


def test_reward_labels_are_the_taken_actions_reward_and_nan_elsewhere():
    buf = _buffer("reward")
    for t in range(10):
        buf.add(_obs(t / 100), _obs((t + 1) / 100), np.array([t % 6]), np.array([t + 0.5]), np.array([False]), [{}])
    s = buf.sample(32)
    g, a = s.gains.numpy(), s.actions.view(-1).numpy()
    t = np.round(s.observations[:, 0, 0].numpy() * 100)
    np.testing.assert_allclose(g[np.arange(32), a], t + 0.5)
    other = np.ones_like(g, bool)
    other[np.arange(32), a] = False
    assert np.isnan(g[other]).all()


def test_an_unstaged_add_is_unlabelled_and_a_wrong_shape_is_refused():
    buf = _buffer("peek")
    buf.add(_obs(0.0), _obs(0.01), np.array([0]), np.array([1.0]), np.array([False]), [{}])
    assert np.isnan(buf.gains[0]).all()
    with pytest.raises(ValueError, match=r"gains must have shape \(1, 6\)"):
        buf.stage_gains(np.zeros(6))


def test_the_gain_head_learns_the_peek_labels_better_than_a_constant():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        model = Rainbow("PointCloudPolicy", _env(), aux_gain_coef=1.0, aux_gain_labels="peek", learning_rate=3e-3,
                        **{**TINY, "learning_starts": 100})
        model.learn(100)  # fills the buffer with labels, no update yet
        th.manual_seed(0)
        np.random.seed(0)
        batch = model.replay_buffer.sample(200)
        target = th.log1p(batch.gains)

        def mse():
            with th.no_grad():
                _, pred = model.q_net.logits_and_gains(batch.observations)
            return float(((pred - target) ** 2).mean())

        before = mse()
        model.learn(600, reset_num_timesteps=False)
        after = mse()
    finally:
        th.set_num_threads(threads)
    constant = float(((target - target.mean(dim=0)) ** 2).mean())  # the best per-action constant
    assert after < 0.8 * before and after < constant, (before, after, constant)


def test_the_aux_loss_reaches_the_shared_extractor():
    grads = {}
    for coef in (0.0, 1.0):
        th.manual_seed(0)
        model = Rainbow("PointCloudPolicy", _env(), aux_gain_coef=1.0, aux_gain_labels="peek", **TINY)
        model.learn(40)
        model.aux_gain_coef = coef
        np.random.seed(0)
        data = model.replay_buffer.sample(16)
        td, extras = model._losses(data)
        loss = td.mean() + sum(extras.values())
        model.policy.optimizer.zero_grad()
        loss.backward()
        grads[coef] = th.cat([p.grad.flatten() for p in model.q_net.features_extractor.parameters() if p.grad is not None])
        head = [p.grad for p in model.q_net.gain_head.parameters()]
        assert all(g is None for g in head) if coef == 0 else all(g is not None and g.abs().sum() > 0 for g in head)
    assert not th.allclose(grads[0.0], grads[1.0])


def test_gain_head_survives_save_and_plain_sb3_load(tmp_path):
    env = _env(n_envs=1)
    model = Rainbow("PointCloudPolicy", env, aux_gain_coef=0.5, aux_gain_labels="reward", **TINY)
    model.learn(40)
    model.save(tmp_path / "m.zip")
    for cls in (Rainbow, DQN):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            loaded = cls.load(tmp_path / "m.zip", buffer_size=1)
        # SB3 2.9 warns that a saved n_steps > 1 is ignored with a custom buffer: ours does the returns
        assert not [w for w in caught if "n_steps" in str(w.message)], cls
        assert loaded.policy.q_net.gain_head is not None
        for a, b in zip(loaded.policy.state_dict().values(), model.policy.state_dict().values()):
            assert th.equal(a, b)
    again = Rainbow.load(tmp_path / "m.zip", buffer_size=1)
    assert again.aux_gain_labels == "reward"
    assert again.n_steps == model.n_steps == again.replay_buffer.n_steps == 3  # from the buffer's kwargs


def test_the_switch_off_builds_no_head_and_no_labels():
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), **TINY)
    assert model.policy.q_net.gain_head is None and model.replay_buffer.gain_labels is None
    with pytest.raises(ValueError, match="no gain head"):
        model.q_net.logits_and_gains(th.zeros(1, *model.observation_space.shape))


@pytest.mark.parametrize("kw, match", [
    ({"aux_gain_coef": -1.0}, "aux_gain_coef must be >= 0.0, got -1.0"),
    ({"aux_gain_coef": float("nan")}, "aux_gain_coef must be a finite number, got nan"),
    ({"aux_gain_coef": True}, "aux_gain_coef must be a finite number, got True"),
    ({"aux_gain_coef": "1"}, "aux_gain_coef must be a finite number, got '1'"),
    ({"aux_gain_coef": 1.0, "aux_gain_labels": "oracle"}, "aux_gain_labels must be one of 'peek', 'reward', got 'oracle'"),
])
def test_bad_aux_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, **kw})


def test_bad_gain_labels_and_aux_gain_flag_are_refused():
    with pytest.raises(ValueError, match="gain_labels must be one of"):
        _buffer("everything")
    with pytest.raises(ValueError, match="aux_gain must be True or False"):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, "policy_kwargs": {**TINY["policy_kwargs"], "aux_gain": "yes"}})


@pytest.mark.parametrize("terminal", [False, True])
def test_time_limit_is_a_terminal_only_when_asked(terminal):
    env = _env(n_envs=1, max_episode_steps=8, time_feature=True, time_horizon=8)
    model = MaskedDQN("PointCloudPolicy", env, n_steps=1, learning_starts=100,
                      policy_kwargs={"features_extractor_kwargs": TINY_EX, "net_arch": [32]}, buffer_size=100,
                      replay_buffer_kwargs={"handle_timeout_termination": not terminal}, seed=0)
    model.learn(16)
    buf = model.replay_buffer
    s = buf._main_samples(np.arange(16), np.zeros(16, np.int64), None, np.ones(16, np.float32))
    ends = np.array([7, 15])  # the 8th step of each episode hits the time limit
    assert (s["dones"][ends] == (1.0 if terminal else 0.0)).all()
    assert (np.delete(s["dones"], ends) == 0).all()


def test_a_save_that_fails_midway_leaves_the_old_model_and_no_stray_file(tmp_path, monkeypatch):
    """The final model is written whole or not at all (a kill mid-save once left a 0-byte zip)."""
    import stable_baselines3.common.save_util as save_util

    model = Rainbow("PointCloudPolicy", _env(n_envs=1), **TINY)
    path = tmp_path / "SearchCoverage-v0"
    model.save(path)  # SB3's rule: .zip is added
    before = (tmp_path / "SearchCoverage-v0.zip").read_bytes()
    assert Rainbow.load(tmp_path / "SearchCoverage-v0.zip").num_timesteps == 0

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(save_util, "save_to_zip_file", full_disk)
    monkeypatch.setattr("stable_baselines3.common.base_class.save_to_zip_file", full_disk)
    with pytest.raises(OSError, match="No space left"):
        model.save(path)
    assert (tmp_path / "SearchCoverage-v0.zip").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["SearchCoverage-v0.zip"]
