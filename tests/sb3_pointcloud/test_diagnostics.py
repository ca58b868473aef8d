"""The early-play diagnosis (issue 23's measurements): its summary against a hand-computed
record, and its record against the env's own rewards."""

import gymnasium as gym
import numpy as np
import pytest

import search_coverage_envs  # noqa: F401  (registers the ids)
from sb3_pointcloud.baselines import make_baseline
from sb3_pointcloud.diagnostics import play_with_gains, reading_stats
from sb3_pointcloud.presets import TINY_ENV
from search_coverage_envs.contract import ACTION_NAMES

nan = np.nan


def test_the_summary_of_a_hand_made_record():
    record = {  # 2 episodes x 3 steps x 3 actions; episode 1 ended after 2 steps
        "gains": np.array([[[0, 5, nan], [2, 2, 1], [1, 0, 0]],
                           [[0, 0, 0], [4, 1, 3], [nan, nan, nan]]], dtype=float),
        "actions": np.array([[1, 0, 1], [2, 2, -1]]),
        "q": np.array([[[1, 3, 9], [0, 1, 2], [nan, nan, nan]],
                       [[5, 6, 7], [4, 1, 3], [nan, nan, nan]]], dtype=float),
    }
    r = reading_stats(record, ("a", "b", "c"))
    assert r["steps"] == 5
    assert r["first_action"] == {"a": 0, "b": 1, "c": 1}
    assert r["action_share"] == pytest.approx({"a": 0.2, "b": 0.4, "c": 0.4})
    # states with a positive gain: (0,0) hit, (0,1) a tie hit, (0,2) miss, (1,1) miss; (1,0) gains nothing
    assert r["best_share"] == pytest.approx(2 / 4)
    assert r["lost_per_step"] == pytest.approx((0 + 0 + 1 + 0 + 1) / 5)
    assert r["offered_per_step"] == pytest.approx((5 + 2 + 1 + 0 + 4) / 5)
    # within a state, over the legal actions: (0,0) [1,3] vs [0,5] -> 1; (0,1) [0,1,2] vs [2,2,1]
    # -> -sqrt(3)/2; (1,1) -> 1; (1,0) constant gains and (0,2) no Q: left out
    assert r["q_gain_corr"] == pytest.approx((1 - np.sqrt(3) / 2 + 1) / 3)
    assert r["q_gain_corr_states"] == 3
    assert "head_best_share" not in r  # no gain head recorded
    with pytest.raises(ValueError, match="action_names has 2 names for 3 actions"):
        reading_stats(record, ("a", "b"))


def test_the_gain_heads_reading_of_a_hand_made_record():
    record = {  # as above, with a gain head's predictions instead of Q
        "gains": np.array([[[0, 5, nan], [2, 2, 1], [1, 0, 0]],
                           [[0, 0, 0], [4, 1, 3], [nan, nan, nan]]], dtype=float),
        "actions": np.array([[1, 0, 1], [2, 2, -1]]),
        "q": np.full((2, 3, 3), nan),
        "head": np.array([[[1, 2, 9], [0, 0, 5], [0, 3, 0]],
                          [[1, 0, 0], [3, 1, 2], [nan, nan, nan]]], dtype=float),
    }
    r = reading_stats(record, ("a", "b", "c"))
    # the head's legal argmax: (0,0) b (its 9 on c is illegal) gains 5, the most: hit; (0,1) c: miss;
    # (0,2) b: miss; (1,1) a: hit; (1,0) gains nothing and is left out
    assert r["head_best_share"] == pytest.approx(2 / 4)
    # (0,0) [1,2] vs [0,5] -> 1; (0,1) [0,0,5] vs [2,2,1] -> -1; (0,2) [0,3,0] vs [1,0,0] -> -1/2;
    # (1,1) [3,1,2] vs [4,1,3] -> 3 / sqrt(2 * 42/9)
    assert r["head_gain_corr"] == pytest.approx((1 - 1 - 0.5 + 3 / np.sqrt(2 * 42 / 9)) / 4)


def _env():
    return gym.make("SearchCoverage-v0", max_episode_steps=40, **TINY_ENV)


def test_the_recorded_gains_are_what_the_steps_then_bring():
    env = _env()
    rec = play_with_gains(make_baseline("random", env, seed=0), env, episodes=2, steps=25, seed=1000)
    legal = ~np.isnan(rec["gains"])
    assert (rec["actions"] >= 0).all() and legal.all(axis=2).sum() < legal.shape[0] * legal.shape[1]  # some illegal
    taken = np.take_along_axis(rec["gains"], rec["actions"][..., None], axis=2)[..., 0]
    np.testing.assert_allclose(taken, rec["rewards"])  # peek(a) is what step(a) then returned
    greedy = reading_stats(play_with_gains(make_baseline("greedy", env), env, 2, 25, seed=1000), ACTION_NAMES)
    rand = reading_stats(rec, ACTION_NAMES)
    assert greedy["best_share"] == 1.0 and greedy["lost_per_step"] == 0.0
    assert rand["best_share"] < 0.8 and rand["lost_per_step"] > 0


@pytest.mark.parametrize("kw, match", [({"episodes": 0}, "episodes must be an integer >= 1, got 0"),
                                       ({"steps": 2.5}, "steps must be an integer >= 1, got 2.5")])
def test_bad_play_arguments_are_refused(kw, match):
    env = _env()
    with pytest.raises(ValueError, match=match):
        play_with_gains(make_baseline("random", env), env, **{"episodes": 1, "steps": 5, **kw})
