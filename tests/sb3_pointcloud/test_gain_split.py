"""Rainbow's ``aux_gain_split``: Q = the gain head's first reward + the categorical head's
return after it. Checked against a brute-force C51 projection written here (a loop over atoms)
and against the Bellman split by hand, not against the implementation's own projection."""

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from test_aux_gain import TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import Rainbow


def _split_model(**kw):
    return Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, aux_gain_split=True, **{**TINY, **kw})


def _brute_projection(values: np.ndarray, probs: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Mass probs[j] at values[j], split between the two atoms around it (C51, one atom at a time)."""
    out = np.zeros_like(support)
    dz = support[1] - support[0]
    for v, p in zip(values, probs):
        v = min(max(v, support[0]), support[-1])
        b = (v - support[0]) / dz
        lo = int(np.floor(b + 1e-9))
        if abs(b - round(b)) < 1e-6:
            out[int(round(b))] += p
        else:
            out[lo] += p * (lo + 1 - b)
            out[lo + 1] += p * (b - lo)
    return out


def test_the_split_q_is_the_gain_heads_first_reward_plus_the_rest():
    model = _split_model()
    model.learn(60)
    obs = th.as_tensor(model.replay_buffer.sample(8).observations)
    model.policy.set_training_mode(False)  # spectral norm's power iteration steps only in training
    net = model.q_net
    with th.no_grad():
        logits, gains = net.logits_and_gains(obs)
        expected = (logits.softmax(-1) * net.support).sum(-1) + th.expm1(gains)
        th.testing.assert_close(net(obs), expected)
        # The switch off reads the categorical head alone.
        net.gain_split = False
        th.testing.assert_close(net(obs), (logits.softmax(-1) * net.support).sum(-1))
        net.gain_split = True
    # Acting takes the masked argmax of the split Q.
    o = obs[0].numpy()
    mask = np.array([True, False, True, True, False, True])
    action, _ = model.predict(o, deterministic=True, action_masks=mask)
    q = expected[0].numpy().copy()
    q[~mask] = -np.inf
    assert int(action) == int(q.argmax())


@pytest.mark.parametrize("fraction", [1.0, 0.4])
def test_the_split_target_is_the_return_after_the_first_reward(fraction):
    model = _split_model(n_steps=3, gamma=0.9, aux_gain_peek_fraction=fraction)
    model.learn(120)
    model.policy.set_training_mode(False)  # one fixed network for the loss and for this check
    np.random.seed(1)
    data = model.replay_buffer.sample(32)
    support = model.q_net.support.numpy().astype(np.float64)
    with th.no_grad():
        next_logits, next_gains = model.q_net_target.logits_and_gains(data.next_observations)
        next_probs = next_logits.softmax(-1).numpy()
        online_logits, online_gains = model.q_net.logits_and_gains(data.next_observations)
        next_q = ((online_logits.softmax(-1) * model.q_net.support).sum(-1) + th.expm1(online_gains)).numpy()
    legal = data.next_action_masks.numpy().astype(bool)
    td, extras = model._losses(data)  # the loss's own target, and the online forward
    with th.no_grad():
        logits, pred = model.q_net.logits_and_gains(data.observations)
    log_p = logits.log_softmax(-1).numpy()
    rewards, dones, discounts = (x.numpy().reshape(-1) for x in (data.rewards, data.dones, data.discounts))
    actions = data.actions.numpy().reshape(-1)
    gains = data.gains.numpy()
    unlabelled = np.isnan(gains).all(axis=1)
    assert unlabelled.any() == (fraction < 1) and not unlabelled.all()
    for i in range(len(actions)):
        a_next = int(np.where(legal[i], next_q[i], -np.inf).argmax())
        # The taken action's label (the reward it brought), or the gain head's estimate without one.
        first = float(np.expm1(pred[i, actions[i]].item())) if unlabelled[i] else gains[i, actions[i]]
        # F(s, a) = (R_n - r_t) + gamma^n * (g'(s', a*) + F'(s', a*)), no bootstrap at a terminal
        g_next = float(np.expm1(next_gains[i, a_next].item()))
        values = rewards[i] - first + (1 - dones[i]) * discounts[i] * (g_next + support)
        target = _brute_projection(values, next_probs[i, a_next].astype(np.float64), support)
        np.testing.assert_allclose(target.sum(), 1.0, atol=1e-5)
        ce = -(target * log_p[i, actions[i]]).sum()
        np.testing.assert_allclose(float(td[i].detach()), ce, rtol=1e-4, atol=1e-4)
    assert "aux_gain_loss" in extras


def test_the_split_survives_save_and_plain_sb3_load(tmp_path):
    model = _split_model()
    model.learn(40)
    model.save(tmp_path / "m.zip")
    obs = th.as_tensor(model.replay_buffer.sample(4).observations)
    model.policy.set_training_mode(False)
    with th.no_grad():
        q = model.q_net(obs)
    for cls in (Rainbow, DQN):
        loaded = cls.load(tmp_path / "m.zip", buffer_size=1)
        loaded.policy.set_training_mode(False)
        assert loaded.policy.q_net.gain_split is True
        with th.no_grad():
            th.testing.assert_close(loaded.policy.q_net(obs), q)


def test_without_the_switch_a_saved_model_holds_no_split_flag(tmp_path):
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, **TINY)
    assert model.q_net.gain_split is False
    assert "gain_split" not in model.policy._get_constructor_parameters()


@pytest.mark.parametrize("kw, match", [
    ({"aux_gain_split": True}, r"aux_gain_split=True .* needs the gain head \(aux_gain_coef > 0\)"),
    ({"aux_gain_split": 1, "aux_gain_coef": 1.0}, "aux_gain_split must be True or False, got 1"),
    ({"aux_gain_split": True, "aux_gain_coef": 1.0, "aux_margin_coef": 1.0}, "not supported"),
])
def test_bad_split_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, **kw})


def test_a_split_policy_without_a_gain_head_is_refused():
    kwargs = {**TINY, "policy_kwargs": {**TINY["policy_kwargs"], "gain_split": True}}
    with pytest.raises(ValueError, match="gain_split=True reads the gain head: build it with aux_gain=True"):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **kwargs)
