"""Dueling heads, spectral norm and target sync, and save/load with plain SB3 classes."""

import numpy as np
import pytest
import torch as th
from sb3_contrib import QRDQN
from stable_baselines3 import DQN

from sb3_pointcloud import C51Policy, DuelingDQNPolicy, DuelingQRDQNPolicy
from sb3_pointcloud.policies import DuelingHead, SpectralLinear
from search_coverage_envs.search_coverage import SearchCoverageEnv

TINY = {"features_extractor_kwargs": {"arch": "Cs32h2", "k": 8, "block_dims": (32,), "attn_dim": 32,
                                      "embed_dim": 16}, "net_arch": [32]}
CASES = [(DQN, DuelingDQNPolicy, {}), (DQN, C51Policy, {"n_atoms": 11, "v_max": 50.0}),
         (QRDQN, DuelingQRDQNPolicy, {"n_quantiles": 7})]


@pytest.fixture(scope="module")
def env():
    return SearchCoverageEnv(sensor_resolution=(80, 48), max_points=192)


def _model(env, algo, policy, extra, **kw):
    return algo(policy, env, policy_kwargs={**TINY, **extra}, learning_starts=16, buffer_size=300, batch_size=8,
                seed=0, **kw)


def test_dueling_head_is_mean_centred():
    head = DuelingHead(5, 4, 3, [8], th.nn.ReLU).eval()  # eval: no power-iteration step between calls
    f = th.randn(6, 5)
    q = head(f)
    v = head.value(f)[:, None, :]
    assert q.shape == (6, 4, 3)
    th.testing.assert_close(q.mean(dim=1, keepdim=True), v)


def test_head_shapes(env):
    obs = th.as_tensor(env.reset(seed=0)[0])[None].repeat(3, 1, 1)
    for algo, policy, extra in CASES:
        m = _model(env, algo, policy, extra)
        net = m.policy.quantile_net if algo is QRDQN else m.policy.q_net
        with th.no_grad():
            out = net(obs)
        if algo is QRDQN:
            assert out.shape == (3, 7, 6)
        else:
            assert out.shape == (3, 6)
        if policy is C51Policy:
            assert net.logits(obs).shape == (3, 6, 11)
            assert net.support[0] == 0.0 and net.support[-1] == 50.0
            assert "support" in dict(net.named_buffers())


def test_spectral_linear_normalises_the_largest_singular_value():
    th.manual_seed(0)
    lin = SpectralLinear(20, 30)
    for _ in range(50):
        lin(th.zeros(1, 20))
    sigma = th.linalg.matrix_norm(lin.weight / lin.sigma(), ord=2)
    assert abs(float(sigma) - 1.0) < 1e-3


def test_spectral_norm_switch(env):
    m = _model(env, DQN, DuelingDQNPolicy, {"spectral_norm": False})
    assert not any(isinstance(x, SpectralLinear) for x in m.policy.modules())
    m = _model(env, DQN, DuelingDQNPolicy, {})
    assert sum(isinstance(x, SpectralLinear) for x in m.policy.q_net.modules()) == 2


@pytest.mark.parametrize("algo, policy, extra", CASES)
def test_online_and_target_equal_after_sync_spectral_norm_included(env, algo, policy, extra):
    m = _model(env, algo, policy, extra, target_update_interval=10_000)
    m.learn(64)
    online = m.policy.quantile_net if algo is QRDQN else m.policy.q_net
    target = m.policy.quantile_net_target if algo is QRDQN else m.policy.q_net_target
    obs = th.as_tensor(env.reset(seed=1)[0])[None]
    online.eval()
    with th.no_grad():
        before = (online(obs) - target(obs)).abs().max()
    assert before > 0, "training should have moved the online net"
    m.target_update_interval = 1
    m._on_step()  # SB3's own target update
    with th.no_grad():
        th.testing.assert_close(online(obs), target(obs), rtol=0, atol=0)


@pytest.mark.parametrize("algo, policy, extra", CASES)
def test_save_load_round_trip_with_plain_sb3_class(env, algo, policy, extra, tmp_path):
    m = _model(env, algo, policy, extra)
    m.learn(40)
    m.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", buffer_size=1)
    assert type(loaded.policy) is policy
    rng = np.random.default_rng(0)
    obs = []
    o, _ = env.reset(seed=3)
    for _ in range(6):
        o, *_ = env.step(rng.choice(np.flatnonzero(env.action_masks())))
        obs.append(o)
    obs = np.stack(obs)
    a1, _ = m.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)


def test_shared_neighbours_give_the_same_loss_and_gradients():
    """The policy's neighbour cache (online and target extractors share one) changes no number."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(40, 24), max_points=192)),
                       n_envs=1, seed=0)
    model = Rainbow("PointCloudPolicy", env, learning_starts=10, buffer_size=200, batch_size=8, seed=0,
                    policy_kwargs={"n_atoms": 11, "v_max": 100.0, "net_arch": [16], "features_extractor_kwargs":
                                   {"arch": "Cs16s8h2", "k": 8, "embed_dim": 8, "block_dims": (16, 16), "attn_dim": 16}})
    model.learn(40)
    cache = model.policy._neighbour_cache
    assert model.q_net.features_extractor.neighbour_cache is cache
    assert model.q_net_target.features_extractor.neighbour_cache is cache
    th.manual_seed(0)
    data = model.replay_buffer.sample(8)

    state = {k: v.clone() for k, v in model.policy.state_dict().items()}

    def loss_and_grads(share: bool):
        model.policy.load_state_dict(state)  # spectral norm's power iteration moves its vectors per forward
        model.policy.optimizer.zero_grad()
        if share:
            loss = model._per_sample_loss(data).mean()
        else:  # a fresh cache per net: nothing shared
            from sb3_pointcloud.extractor import NeighbourCache

            model.q_net_target.features_extractor.neighbour_cache = NeighbourCache()
            try:
                loss = model._per_sample_loss(data).mean()
            finally:
                model.q_net_target.features_extractor.neighbour_cache = cache
        loss.backward()
        return float(loss), [p.grad.clone() for p in model.policy.q_net.parameters() if p.grad is not None]

    calls = []
    original_put = cache.put
    cache.put = lambda key, value: (calls.append(key), original_put(key, value))[1]
    with_cache, grads_with = loss_and_grads(True)
    assert calls, "the cache was never filled"
    del cache.put
    without, grads_without = loss_and_grads(False)
    assert with_cache == without
    assert all(th.equal(a, b) for a, b in zip(grads_with, grads_without))
    assert len(cache) == 0  # nothing kept outside the block
