"""The ``advantage`` gain reader: the gain head is a linear readout of the advantage stream's last
hidden layer. Checked by recomputing that layer by hand from the stream's own modules, and by
where the gain loss's gradient goes (the advantage stream's hidden layer, never the value stream)."""

import numpy as np
import pytest
import torch as th
from test_aux_gain import TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import Rainbow

ADV_KW = {**TINY, "policy_kwargs": {**TINY["policy_kwargs"], "gain_reader": "advantage"}}


def _model():
    return Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, **ADV_KW)


def test_the_gains_are_a_linear_readout_of_the_advantage_hidden_layer():
    net = _model().q_net
    net.set_training_mode(False)  # the spectral layer's power iteration steps on every training pass
    obs = th.as_tensor(np.stack([net.observation_space.sample() for _ in range(5)]))
    logits, gains = net.logits_and_gains(obs)
    features = net.extract_features(obs, net.features_extractor)
    first, act = net.q_net.advantage[0], net.q_net.advantage[1]
    hidden = act(first(features))  # net_arch=[32]: one hidden layer, then the output layer
    expect = hidden @ net.gain_head.weight.T + net.gain_head.bias
    th.testing.assert_close(gains, expect)
    assert gains.shape == (5, 6) and net.gain_head.in_features == 32
    th.testing.assert_close(logits, net.logits(obs))  # the Q the agent acts on is the plain head's


def test_the_gain_loss_trains_the_advantage_stream_and_not_the_value_stream():
    net = _model().q_net
    obs = th.as_tensor(np.stack([net.observation_space.sample() for _ in range(4)]))
    _, gains = net.logits_and_gains(obs)
    net.zero_grad()
    gains.square().sum().backward()
    grad = lambda module: sum(float(p.grad.abs().sum()) for p in module.parameters() if p.grad is not None)
    assert grad(net.q_net.advantage[0]) > 0
    assert grad(net.q_net.advantage[-1]) == 0  # the advantage output layer is not on the path
    assert grad(net.q_net.value) == 0


def test_the_advantage_reader_learns_saves_and_loads(tmp_path):
    model = _model()
    before = [p.detach().clone() for p in model.q_net.gain_head.parameters()]
    model.learn(60)
    assert any(not th.equal(b, p) for b, p in zip(before, model.q_net.gain_head.parameters()))
    assert "train/aux_gain_loss" in model.logger.name_to_value
    obs = model.replay_buffer.sample(4).observations.numpy()
    gains = model.predict_gains(obs)
    model.save(tmp_path / "adv.zip")
    loaded = Rainbow.load(tmp_path / "adv.zip")
    assert loaded.q_net.gain_reader == "advantage"
    np.testing.assert_allclose(loaded.predict_gains(obs), gains, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("coef, net_arch, match", [
    (0.0, [32], "aux_gain=True"),
    (1.0, [], "net_arch needs at least one width"),
])
def test_bad_advantage_reader_settings_are_refused(coef, net_arch, match):
    kw = {**ADV_KW, "policy_kwargs": {**ADV_KW["policy_kwargs"], "net_arch": net_arch}}
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=coef, **kw)
