"""Issue 23's greedy teacher in exploration (Rainbow ``explore_greedy``): a share of the
exploratory steps takes the peeked best action. Checked against the greedy oracle itself,
played on the same layout, and against the binomial count its share implies."""

import numpy as np
import pytest
from test_aux_gain import ENV_KW, TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import CollisionFreeWrapper, Rainbow
from sb3_pointcloud.baselines import GreedyOracle
from search_coverage_envs.search_coverage import SearchCoverageEnv

ALL_EXPLORE = {**TINY, "learning_starts": 10_000}  # every step before learning_starts explores


def _greedy_episode(seed: int, steps: int) -> tuple[list[int], list[float]]:
    """The greedy oracle's actions on the layout reset(seed=seed), and the best gain on offer at each."""
    env = CollisionFreeWrapper(SearchCoverageEnv(**ENV_KW))
    obs, _ = env.reset(seed=seed)
    oracle, actions, best = GreedyOracle(env), [], []
    for _ in range(steps):
        legal = np.flatnonzero(env.action_masks())
        best.append(max(env.peek(int(a)) for a in legal))
        a = int(oracle.predict(obs)[0])
        actions.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return actions, best


def test_at_share_1_exploration_plays_the_greedy_oracles_episode():
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), explore_greedy=1.0, **ALL_EXPLORE)
    model.learn(40)
    taken = model.replay_buffer.actions[:40, 0].astype(int).tolist()
    greedy, best = _greedy_episode(seed=0, steps=40)  # make_vec_env(seed=0): the first reset is seed 0
    # Until the first step where nothing gains anything (the teacher then leaves it to chance),
    # the two episodes are the same, action by action.
    n = next((t for t, g in enumerate(best) if g <= 0), len(best))
    assert n >= 10, f"the layout offers a gain for only {n} steps: pick another"
    assert taken[:n] == greedy[:n]
    assert model._n_teacher >= n  # the teacher took at least those steps


def test_a_share_takes_the_teacher_at_about_that_rate_where_some_action_gains():
    def run(share):
        model = Rainbow("PointCloudPolicy", _env(n_envs=1), explore_greedy=share, aux_gain_coef=1.0, **ALL_EXPLORE)
        model.learn(400)
        buf = model.replay_buffer
        gains, actions = buf.gains[: buf.pos, 0], buf.actions[: buf.pos, 0].astype(int)
        assert not np.isnan(gains).any()  # the gain head's labels are still staged on every step
        positive = gains.max(axis=-1) > 0
        best = gains[np.arange(len(gains)), actions] >= gains.max(axis=-1)  # a most-gaining action taken
        return model, int(positive.sum()), float(best[positive].mean())

    model, n, best_half = run(0.5)
    assert n >= 100, n
    # Binomial(n, 0.5): outside 4.5 sd of n / 2 is a failure, not chance.
    assert abs(model._n_teacher - n / 2) <= 4.5 * np.sqrt(n / 4), (model._n_teacher, n)
    # Half the steps take a best action for sure, the other half as often as random play does
    # (measured with the switch off); 0.1 of slack for two samples of a few hundred steps.
    _, _, best_random = run(0.0)
    assert best_half >= 0.5 + 0.5 * best_random - 0.1, (best_half, best_random)


def test_the_switch_off_asks_no_peek_labels_and_on_asks_six_a_step():
    calls = []

    class Counting(SearchCoverageEnv):
        def peek(self, action):
            calls.append(action)
            return super().peek(action)

    from stable_baselines3.common.env_util import make_vec_env
    env = make_vec_env(lambda: CollisionFreeWrapper(Counting(**ENV_KW)), n_envs=1, seed=0)
    off = Rainbow("PointCloudPolicy", env, **ALL_EXPLORE).learn(20)
    assert len(calls) == off._n_illegal  # only an illegal proposal's collision reward asks peek
    calls.clear()
    on = Rainbow("PointCloudPolicy", env, explore_greedy=0.5, **ALL_EXPLORE).learn(20)
    assert len(calls) == 20 * 6 + on._n_illegal  # six peeks a step for the teacher
    calls.clear()
    # Once ε reaches 0 (after learning_starts, at 1 % of the run) no step explores: no more peeks.
    ended = Rainbow("PointCloudPolicy", env, explore_greedy=0.5, **{**ALL_EXPLORE, "learning_starts": 10,
                                                                   "exploration_fraction": 0.01}).learn(40)
    assert ended.exploration_rate == 0.0
    assert len(calls) == 10 * 6 + ended._n_illegal


def test_the_share_survives_save_and_load_and_training_goes_on(tmp_path):
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), explore_greedy=0.25, **TINY)
    model.learn(40)
    model.save(tmp_path / "m.zip")
    loaded = Rainbow.load(tmp_path / "m.zip", env=_env(n_envs=1))
    assert loaded.explore_greedy == 0.25
    loaded.learn(40, reset_num_timesteps=False)  # the teacher's generator is made afresh
    assert "rollout/teacher_share" in loaded.logger.name_to_value


@pytest.mark.parametrize("kw, match", [
    ({"explore_greedy": 1.5}, r"explore_greedy must be a number in \[0, 1\], got 1.5"),
    ({"explore_greedy": -0.1}, r"explore_greedy must be a number in \[0, 1\], got -0.1"),
    ({"explore_greedy": True}, r"explore_greedy must be a number in \[0, 1\], got True"),
    ({"explore_greedy": "0.5"}, r"explore_greedy must be a number in \[0, 1\], got '0.5'"),
    ({"explore_greedy": 0.5, "aux_gain_labels": "reward"}, "explore_greedy > 0 needs aux_gain_labels='peek'"),
])
def test_bad_teacher_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, **kw})
