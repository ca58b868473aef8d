"""Masked algorithms: collision-free exploration, projection, predict, save/load, learning."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN, MaskedQRDQN, Rainbow
from sb3_pointcloud.algorithms import categorical_projection
from sb3_pointcloud.presets import TINY_ENV, TINY_EXTRACTOR
from sb3_pointcloud.wrappers import IllegalActionError
from search_coverage_envs.search_coverage import SearchCoverageEnv

TINY_EX = TINY_EXTRACTOR
ENV_KW = TINY_ENV
ALGOS = [MaskedDQN, MaskedQRDQN, Rainbow]


class Recorder(gym.Wrapper):
    """Remembers the legal mask of every observation the agent was shown."""

    seen: dict = {}

    def _note(self, obs):
        Recorder.seen[obs.tobytes()] = self.env.get_wrapper_attr("action_masks")().copy()

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        self._note(obs)
        return obs, info

    def step(self, a):
        out = self.env.step(a)
        self._note(out[0])
        return out


def _make(n_envs=2):
    return make_vec_env(lambda: CollisionFreeWrapper(Recorder(SearchCoverageEnv(**ENV_KW))), n_envs=n_envs, seed=0)


def _model(algo, env, **kw):
    extra = {"n_quantiles": 5} if algo is MaskedQRDQN else ({"n_atoms": 11, "v_max": 100.0} if algo is Rainbow else {})
    return algo("PointCloudPolicy", env, policy_kwargs={"features_extractor_kwargs": TINY_EX, "net_arch": [32],
                                                        **extra},
                learning_starts=30, buffer_size=1000, batch_size=16, seed=0, **kw)


@pytest.mark.parametrize("algo", ALGOS)
def test_illegal_actions_never_executed_but_stored_as_terminal(algo):
    Recorder.seen.clear()
    env = _make()
    model = _model(algo, env, exploration_fraction=0.3)
    model.learn(300)  # the wrapper raises IllegalActionError on any illegal execution
    buf = model.replay_buffer
    n = buf.side_count()
    assert model._n_illegal > 0 and n == model._n_illegal
    side_obs = buf.side.obs.take(np.arange(n))
    for o, a in zip(side_obs, buf.side.actions[:n]):
        # Every stored transition was illegal in the state it came from.
        matches = [m for key, m in Recorder.seen.items()
                   if np.allclose(np.frombuffer(key, np.float32).reshape(o.shape), o, atol=1e-4)]
        assert matches and not matches[0][a]
    s = buf.sample(64)
    side = th.as_tensor(s.indices < 0)
    assert (s.dones[side] == 1).all()


def test_wrapper_refuses_illegal_action_with_a_clear_error():
    env = CollisionFreeWrapper(SearchCoverageEnv(**ENV_KW))
    env.reset(seed=0, options={"pose": (1, 1, 2)})
    with pytest.raises(IllegalActionError, match=r"action 0 is illegal here \(legal actions: \[.*\]\)"):
        env.step(0)
    collide = CollisionFreeWrapper(SearchCoverageEnv(**ENV_KW), on_illegal="collide")
    collide.reset(seed=0, options={"pose": (1, 1, 2)})
    assert collide.step(0)[2] is True
    with pytest.raises(ValueError, match="on_illegal"):
        CollisionFreeWrapper(SearchCoverageEnv(**ENV_KW), on_illegal="ignore")


def test_categorical_projection_matches_brute_force(rng):
    support = th.linspace(0.0, 10.0, 11)
    probs = th.as_tensor(rng.dirichlet(np.ones(11), size=5), dtype=th.float32)
    rewards = th.tensor([[0.0], [1.3], [2.5], [20.0], [0.7]])
    dones = th.tensor([[0.0], [0.0], [1.0], [0.0], [0.0]])
    discounts = th.tensor([[0.9], [0.81], [0.9], [0.5], [1.0]])
    out = categorical_projection(probs, rewards, dones, discounts, support).numpy()
    ref = np.zeros((5, 11))
    z = support.numpy()
    for i in range(5):
        for j in range(11):
            tz = np.clip(rewards[i, 0].item() + (1 - dones[i, 0].item()) * discounts[i, 0].item() * z[j], 0, 10)
            # Split the mass of each target atom between its two neighbours on the grid, by distance.
            for k in range(11):
                ref[i, k] += probs[i, j].item() * max(0.0, 1.0 - abs(tz - z[k]))
    np.testing.assert_allclose(out, ref, atol=1e-5)
    np.testing.assert_allclose(out.sum(1), 1.0, atol=1e-5)


@pytest.mark.parametrize("algo", ALGOS)
def test_masked_predict_never_returns_an_illegal_action(algo):
    env = _make(1)
    model = _model(algo, env)
    raw = SearchCoverageEnv(**ENV_KW)
    rng = np.random.default_rng(0)
    for ep in range(3):
        obs, _ = raw.reset(seed=ep)
        for _ in range(30):
            mask = raw.action_masks()
            for det in (True, False):
                a, _ = model.predict(obs, deterministic=det, action_masks=mask)
                assert mask[int(a)]
            obs, _, term, trunc, _ = raw.step(int(rng.choice(np.flatnonzero(mask))))
            if term or trunc:
                break


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_predict_identical_actions(algo, tmp_path):
    env = _make(1)
    model = _model(algo, env)
    model.learn(80)
    model.save(tmp_path / "m.zip")
    loaded = algo.load(tmp_path / "m.zip", buffer_size=1)
    assert loaded.replay_buffer is None or loaded.replay_buffer.buffer_size == 1
    obs = env.reset()
    masks = np.stack(env.env_method("action_masks"))
    for kw in ({}, {"action_masks": masks}):
        np.testing.assert_array_equal(model.predict(obs, deterministic=True, **kw)[0],
                                      loaded.predict(obs, deterministic=True, **kw)[0])


@pytest.mark.parametrize("algo, plain", [(MaskedDQN, "stable_baselines3:DQN"), (Rainbow, "stable_baselines3:DQN"),
                                         (MaskedQRDQN, "sb3_contrib:QRDQN")])
def test_plain_sb3_load_in_a_fresh_process(algo, plain, tmp_path):
    env = _make(1)
    model = _model(algo, env)
    model.learn(40)
    model.save(tmp_path / "m.zip")
    obs = env.reset()
    np.save(tmp_path / "obs.npy", obs)
    expected = model.predict(obs, deterministic=True)[0].tolist()
    mod, cls = plain.split(":")
    code = (f"import numpy as np, json; from {mod} import {cls}; "
            f"m = {cls}.load(r'{tmp_path / 'm.zip'}', buffer_size=1); "
            f"print(json.dumps(m.predict(np.load(r'{tmp_path / 'obs.npy'}'), deterministic=True)[0].tolist()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == expected


def test_learn_with_progress_bar_and_logged_keys(tmp_path):
    pytest.importorskip("tqdm")
    env = _make(1)
    model = _model(Rainbow, env)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(200, progress_bar=True, log_interval=1)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("train/loss", "rollout/exploration_rate", "rollout/illegal_proposal_rate",
                "rollout/ep_targets_found_mean", "rollout/ep_n_points_mean", "train/per_beta"):
        assert key in header, key


def test_rainbow_refuses_a_non_categorical_policy():
    from sb3_pointcloud import DuelingDQNPolicy

    with pytest.raises(ValueError, match="categorical"):
        Rainbow(DuelingDQNPolicy, _make(1), policy_kwargs={"features_extractor_kwargs": TINY_EX})


# --------------------------------------------------------------------------- masked targets
Q_NEXT = th.tensor([[9.0, 1.0, 2.0, 3.0, 5.0, 0.0]])  # action 0 looks best, but is illegal next


class _FakeQ:
    """Every observation gets the Q-values Q_NEXT (as Q, as constant quantiles, or as C51
    point masses on the atoms nearest to them): the chosen next action shows in the loss."""

    def __init__(self, kind, n=5, support=None):
        self.kind, self.n, self.support = kind, n, support

    def __call__(self, obs):
        q = Q_NEXT.repeat(len(obs), 1)
        if self.kind == "qr":
            return q[:, None, :].repeat(1, self.n, 1)  # (B, N, A)
        if self.kind == "c51":
            return (self.logits(obs).softmax(-1) * self.support).sum(-1)
        return q

    def logits(self, obs):
        z = self.support
        nearest = (Q_NEXT[0][:, None] - z[None]).abs().argmin(1)  # (A,)
        logits = th.full((len(obs), len(Q_NEXT[0]), len(z)), -30.0)
        logits[:, th.arange(len(Q_NEXT[0])), nearest] = 30.0
        return logits


def _batch(algo_model, masks):
    from sb3_pointcloud.buffers import Samples

    b = len(masks)
    obs = th.zeros((b, *algo_model.observation_space.shape))
    return Samples(observations=obs, actions=th.full((b, 1), 2), next_observations=obs, dones=th.zeros((b, 1)),
                   rewards=th.ones((b, 1)), discounts=th.full((b, 1), 0.5), weights=th.ones((b, 1)),
                   next_action_masks=th.as_tensor(masks))


@pytest.mark.parametrize("algo", ALGOS)
def test_masked_targets_bootstrap_from_a_legal_next_action(algo):
    from sb3_pointcloud.algorithms.qrdqn import quantile_huber_per_sample

    env = _make(1)
    mask = np.array([[False, True, True, True, True, True]])  # the largest Q (action 0) is illegal
    losses = {}
    for masked in (True, False):
        model = _model(algo, env, masked_targets=masked)
        if algo is MaskedQRDQN:
            model.quantile_net = model.quantile_net_target = _FakeQ("qr")
        elif algo is Rainbow:
            fake = _FakeQ("c51", support=model.q_net.support.clone())
            model.q_net = model.q_net_target = fake
        else:
            model.q_net = model.q_net_target = _FakeQ("q")
        losses[masked] = float(model._per_sample_loss(_batch(model, mask))[0])

    def expected(next_a):
        target = 1.0 + 0.5 * Q_NEXT[0, next_a]
        current = Q_NEXT[0, 2]
        if algo is MaskedDQN:
            return float(th.nn.functional.smooth_l1_loss(current, target))
        if algo is MaskedQRDQN:
            return float(quantile_huber_per_sample(th.full((1, 5), float(current)), th.full((1, 5), float(target)))[0])
        z = model.q_net.support
        probs = fake.logits(th.zeros(1, 1)).softmax(-1)[0]  # (A, Z)
        m = categorical_projection(probs[next_a][None], th.ones(1, 1), th.zeros(1, 1), th.full((1, 1), 0.5), z)
        return float(-(m * probs[2].log()).sum())

    assert losses[True] == pytest.approx(expected(4), rel=1e-4)  # the best legal action
    assert losses[False] == pytest.approx(expected(0), rel=1e-4)  # the ablation: over all actions
    assert losses[True] != pytest.approx(losses[False])


def test_stored_next_mask_is_the_terminal_observations_after_a_vec_env_timeout():
    """At a timeout the VecEnv resets at once; the mask stored with the transition must be the
    final observation's (from its info), not the new episode's."""
    kw = {**ENV_KW, "max_episode_steps": 5}
    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw)), n_envs=1)
    model = MaskedDQN("PointCloudPolicy", env, policy_kwargs={"features_extractor_kwargs": TINY_EX, "net_arch": [32]},
                      learning_starts=30, buffer_size=1000, batch_size=16, seed=7)  # 5 steps: before learning
    model.learn(5)
    buf = model.replay_buffer
    assert buf.pos >= 5 and buf.timeouts[4, 0] == 1 and buf.dones[4, 0] == 1  # (train_freq 4: 8 steps)
    # The same episode again in a plain env: the model's seed=7 seeds env 0 with reset(seed=7).
    ref = SearchCoverageEnv(**kw)
    ref.reset(seed=7)
    for row in range(5):
        *_, info = ref.step(int(buf.actions[row, 0]))
        stored = np.unpackbits(buf.next_masks[row, 0], count=6).astype(bool)
        np.testing.assert_array_equal(stored, info["action_mask"].astype(bool), err_msg=f"row {row}")
    # The precondition that makes this a test: the next episode, which the VecEnv already
    # shows, starts with another mask.
    assert not np.array_equal(env.reset_infos[0]["action_mask"], info["action_mask"])


@pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device here (the GPU path runs where one is)")
@pytest.mark.parametrize("algo", ALGOS)
def test_training_and_masked_predict_on_cuda(algo):
    """device="cuda" with no other change: extractor, batches sampled to the device, targets, masks."""
    env = _make()
    model = _model(algo, env, device="cuda", prioritized=True, n_steps=3)
    model.learn(80)
    assert model.policy.device.type == "cuda" and model._n_updates > 0
    obs = env.reset()
    masks = np.stack(env.env_method("action_masks"))
    actions, _ = model.predict(obs, deterministic=True, action_masks=masks)
    assert masks[np.arange(len(actions)), actions].all()
