"""Issue 23's demonstrations (DQfD, Hester et al. 2018): ``Rainbow(demo_steps=D)`` lets a teacher
play the first D env steps, marks those rows in the replay, and puts the margin loss on them
alone. Checked against the teacher itself, replayed on a fresh env with the same seed; against
the env's own peek labels (the greedy oracle's choice); and against the loss written row by row."""

import numpy as np
import pytest
import torch as th
from test_aux_gain import ENV_KW, TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import CollisionFreeWrapper, Rainbow
from sb3_pointcloud.baselines import make_baseline
from sb3_pointcloud.buffers import Samples
from search_coverage_envs.search_coverage import SearchCoverageEnv


def test_the_first_steps_are_the_teachers_own_episodes():
    """lookahead-2-seen plays D = 25 steps across episodes of 10 steps (its seen twin reset at each
    episode): the stored moves are those it plays on a fresh env reset with the same seed."""
    model = Rainbow("PointCloudPolicy", _env(n_envs=1, max_episode_steps=10), demo_steps=25,
                    demo_teacher="lookahead-2-seen", aux_gain_labels="peek", aux_margin_coef=1.0,
                    **{**TINY, "learning_starts": 40})
    model.learn(40)
    buf = model.replay_buffer
    stored = buf.actions[:40, 0]

    env = CollisionFreeWrapper(SearchCoverageEnv(**{**ENV_KW, "max_episode_steps": 10}))
    teacher = make_baseline("lookahead-2-seen", env)
    obs, _ = env.reset(seed=0)  # the model's seed: SB3 seeds the first reset of env 0 with it
    played, valued = [], []
    for _ in range(25):
        action = teacher.act(obs)
        played.append(action)
        valued.append(teacher.last_value > 0)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            teacher.reset()
            obs, _ = env.reset()
    np.testing.assert_array_equal(stored[:25], played)
    # marked exactly where the teacher saw something to gain; never after D
    np.testing.assert_array_equal(buf.demo[:25, 0], valued)
    assert 0 < sum(valued) and not buf.demo[25:40].any()
    assert model._n_demo == 25


def test_the_greedy_teachers_moves_are_the_best_peek():
    """Against the env's peek labels, staged by another code path: where some action gains, the
    greedy teacher took the first action that gains the most, and the row is marked."""
    model = Rainbow("PointCloudPolicy", _env(n_envs=2), demo_steps=60, demo_teacher="greedy", aux_gain_coef=1.0,
                    aux_gain_labels="peek", **{**TINY, "learning_starts": 60})
    model.learn(60)
    buf = model.replay_buffer
    gains, actions, demo = buf.gains[:30], buf.actions[:30], buf.demo[:30]  # 30 rows x 2 envs
    gaining = gains.max(-1) > 0
    assert gaining.sum() >= 10
    np.testing.assert_array_equal(actions[gaining], gains[gaining].argmax(-1))
    np.testing.assert_array_equal(demo, gaining)


def _reference(q: np.ndarray, actions: np.ndarray, demo: np.ndarray, margin: float, dz: float) -> float:
    terms = [max(qi[a] + (0.0 if a == ai else margin) for a in range(len(qi))) - qi[ai]
             for qi, ai, di in zip(q, actions, demo) if di]
    return float(np.mean(terms)) / dz if terms else 0.0


def test_the_demo_margin_matches_the_formula_on_marked_rows_only():
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), demo_steps=10, aux_gain_labels="peek", aux_margin_coef=1.0,
                    aux_margin=7.0, **TINY)
    gen = th.Generator().manual_seed(0)
    logits = th.randn(5, 6, 11, generator=gen) * 2
    actions = th.tensor([[1], [4], [0], [5], [2]])
    demo = th.tensor([True, False, True, True, False])
    obs = th.zeros(5, 3, 4)
    data = Samples(observations=obs, actions=actions, next_observations=obs, dones=th.zeros(5, 1),
                   rewards=th.zeros(5, 1), demo=demo)
    q = (logits.softmax(-1) * model.q_net.support).sum(-1).numpy()
    got = float(model._demo_margin_loss(logits, data))
    assert got == pytest.approx(_reference(q, actions.view(-1).numpy(), demo.numpy(), 7.0, dz=10.0), rel=1e-5)
    assert got > 0
    none = Samples(observations=obs, actions=actions, next_observations=obs, dones=th.zeros(5, 1),
                   rewards=th.zeros(5, 1), demo=th.zeros(5, dtype=th.bool))
    assert float(model._demo_margin_loss(logits, none)) == 0.0  # no marked row: 0, not NaN


def test_a_run_with_demonstrations_saves_loads_and_resumes(tmp_path):
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), demo_steps=20, aux_gain_coef=1.0, aux_margin_coef=1.0,
                    **TINY)
    model.learn(50)
    assert "train/aux_margin_loss" in model.logger.name_to_value
    assert model.logger.name_to_value["rollout/demo_moves"] == 20
    model.save(tmp_path / "m")
    loaded = Rainbow.load(tmp_path / "m", env=_env(n_envs=1))
    assert loaded.demo_steps == 20 and loaded.demo_teacher == "lookahead-2-seen"
    loaded.learn(10, reset_num_timesteps=False)  # past D: the agent plays, the teachers are not rebuilt
    assert getattr(loaded, "_demo_teachers", None) is None


@pytest.mark.parametrize("kw, match", [
    ({"demo_steps": -1}, "demo_steps must be an integer >= 0"),
    ({"demo_steps": 2.5}, "demo_steps must be an integer >= 0"),
    ({"demo_steps": True}, "demo_steps must be an integer >= 0"),
    ({"demo_steps": 10, "demo_teacher": "frontier"}, "demo_teacher must name an oracle baseline"),
    ({"demo_steps": 10, "demo_teacher": "lookahead-7"}, "demo_teacher must name an oracle baseline"),
])
def test_bad_demo_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, **kw})
