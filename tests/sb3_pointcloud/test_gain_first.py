"""The gain-first test-time rule (evaluation.GainFirst) and Rainbow.predict_gains.

The rule is checked against a hand-made agent whose predicted gains and Q-choice are known, and
the real head against the network's own forward (expm1 of the head that was trained on
log(1 + gain))."""

import numpy as np
import pytest
import torch as th
from test_aux_gain import TINY, _env

from sb3_pointcloud import Rainbow
from sb3_pointcloud.evaluation import GainFirst, run_agent
from sb3_pointcloud.presets import TINY_ENV
from sb3_pointcloud.wrappers import CollisionFreeWrapper
from search_coverage_envs.search_coverage import SearchCoverageEnv


class _Known:
    """predict_gains returns fixed gains; predict returns the first legal action (a stand-in Q)."""

    has_gain_head = True

    def __init__(self, gains):
        self.gains, self.calls = np.asarray(gains, np.float32)[None], []

    def predict_gains(self, observation):
        return self.gains

    def predict(self, observation, state=None, episode_start=None, deterministic=True, action_masks=None):
        self.calls.append(np.asarray(action_masks).copy())
        return np.int64(np.flatnonzero(action_masks)[0]), state


def test_the_best_legal_predicted_gain_decides_while_it_reaches_the_threshold():
    agent = _Known([1.0, 9.0, 4.0, 30.0, 0.0, 2.0])
    rule = GainFirst(agent, threshold=3.0, n_actions=6)
    masks = np.array([True, True, True, False, True, True])  # action 3 (30 points) is illegal
    action, _ = rule.predict(np.zeros(3), action_masks=masks)
    assert int(action) == 1 and rule.gain_steps == 1 and not agent.calls  # 9 > 4 among the legal ones


def test_below_the_threshold_the_agents_own_masked_choice_decides():
    agent = _Known([1.0, 2.9, 0.0, 30.0, 0.0, 2.0])
    rule = GainFirst(agent, threshold=3.0, n_actions=6)
    masks = np.array([False, False, True, False, True, True])
    action, _ = rule.predict(np.zeros(3), action_masks=masks)
    assert int(action) == 2 and rule.gain_steps == 0 and rule.steps == 1
    np.testing.assert_array_equal(agent.calls[0], masks)  # the masks reach the agent unchanged


@pytest.mark.parametrize("threshold", [-1.0, float("nan"), float("inf"), True])
def test_bad_thresholds_are_refused(threshold):
    with pytest.raises(ValueError, match="threshold must be a finite number of points >= 0"):
        GainFirst(_Known(np.zeros(6)), threshold, 6)


def test_a_model_without_a_gain_head_is_refused():
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), **TINY)
    assert not model.has_gain_head
    with pytest.raises(ValueError, match="gain-first rule needs a model with a gain head"):
        GainFirst(model, 1.0, 6)
    with pytest.raises(ValueError, match="no gain head: train it with aux_gain_coef > 0"):
        model.predict_gains(np.zeros(model.observation_space.shape, np.float32))


def test_predict_gains_is_expm1_of_the_head_and_a_huge_threshold_is_plain_play():
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_coef=1.0, aux_gain_labels="peek", **TINY)
    model.learn(60)
    env = CollisionFreeWrapper(SearchCoverageEnv(**TINY_ENV))
    obs, _ = env.reset(seed=5)
    gains = model.predict_gains(obs)
    with th.no_grad():
        _, head = model.q_net.logits_and_gains(th.as_tensor(obs[None]))
    assert gains.shape == (1, 6) and gains.dtype == np.float32
    np.testing.assert_allclose(gains, np.expm1(head.numpy()), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model.predict_gains(obs.astype(np.float64)), gains, rtol=1e-5, atol=1e-6)

    plain = run_agent(model, env, episodes=2, steps=15, seed=3)
    rule = GainFirst(model, 1e9, 6)
    ruled = run_agent(rule, env, episodes=2, steps=15, seed=3)
    np.testing.assert_array_equal(plain["points"], ruled["points"])
    assert rule.gain_steps == 0 and rule.steps == 30
    low = GainFirst(model, 0.0, 6)  # every step: the best predicted gain
    run_agent(low, env, episodes=1, steps=10, seed=3)
    assert low.gain_steps == low.steps == 10
