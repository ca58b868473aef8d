"""Issue 23's large-margin loss toward the peeked best action (DQfD's J_E with the greedy oracle
as teacher). Checked against a loop over rows written from the formula, and by what it does:
trained on it alone, the masked argmax comes to pick an action that gains the most."""

import numpy as np
import pytest
import torch as th
from test_aux_gain import TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import Rainbow


def _reference(q: np.ndarray, gains: np.ndarray, margin: float, dz: float) -> float:
    """The loss row by row: rows with NaN labels or no positive gain are skipped."""
    terms = []
    for qi, gi in zip(q, gains):
        if np.isnan(gi).any() or gi.max() <= 0:
            continue
        best = [a for a in range(len(gi)) if gi[a] == gi.max()]
        worst_case = max(qi[a] + (0.0 if a in best else margin) for a in range(len(qi)))
        terms.append(worst_case - max(qi[a] for a in best))
    return float(np.mean(terms)) / dz if terms else 0.0


def test_the_margin_loss_matches_the_formula_row_by_row():
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), aux_gain_labels="peek", aux_margin_coef=1.0, aux_margin=7.0,
                    **TINY)
    gen = th.Generator().manual_seed(0)
    logits = th.randn(6, 6, 11, generator=gen) * 2
    gains = th.tensor([[0, 3, 1, 0, 0, 0],       # one best action
                       [2, 0, 2, 0, 1, 0],       # a tie: both are the teacher's
                       [0, 0, 0, 0, 0, 0],       # nothing to gain: no term
                       [np.nan] * 6,             # unlabelled: no term
                       [5, 4, 3, 2, 1, 0.5],
                       [0, 0, 0, 0, 0, 9]], dtype=th.float32)
    support = model.q_net.support
    q = (logits.softmax(-1) * support).sum(-1).numpy()
    got = float(model._margin_loss(logits, gains))
    assert got == pytest.approx(_reference(q, gains.numpy(), 7.0, dz=10.0), rel=1e-5)  # 11 atoms on [0, 100]
    assert got > 0
    # no row to teach gives 0, not NaN
    assert float(model._margin_loss(logits[2:4], gains[2:4])) == 0.0


def test_trained_on_the_margin_alone_the_argmax_takes_the_most_gain():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        model = Rainbow("PointCloudPolicy", _env(), aux_gain_labels="peek", aux_margin_coef=1.0, learning_rate=3e-3,
                        **{**TINY, "learning_starts": 150})
        model.learn(150)  # labelled transitions, no update yet
        th.manual_seed(0)
        np.random.seed(0)
        batch = model.replay_buffer.sample(128)
        g = batch.gains
        teach = ~th.isnan(g).any(1) & (g.amax(1) > 0)
        assert teach.sum() >= 20, int(teach.sum())

        def hits():
            with th.no_grad():
                q = model.q_net(batch.observations)
            pick = q.argmax(1, keepdim=True)
            return float((g.gather(1, pick).squeeze(1) >= g.amax(1))[teach].float().mean())

        before = hits()
        for _ in range(300):
            loss = model._margin_loss(model.q_net.logits(batch.observations), g)
            model.policy.optimizer.zero_grad()
            loss.backward()
            model.policy.optimizer.step()
        after = hits()
    finally:
        th.set_num_threads(threads)
    # 0.07 -> 0.82 here; the tiny net memorises 114 states slowly
    assert after >= 0.7 and after > before + 0.4, (before, after)


def test_the_margin_needs_no_gain_head_and_is_logged():
    model = Rainbow("PointCloudPolicy", _env(), aux_gain_labels="peek", aux_margin_coef=1.0, **TINY)
    assert model.q_net.gain_head is None and model.replay_buffer.gain_labels == "peek"
    model.learn(60)
    assert not np.isnan(model.replay_buffer.gains[: model.replay_buffer.pos]).any()
    assert "train/aux_margin_loss" in model.logger.name_to_value
    assert "train/aux_gain_loss" not in model.logger.name_to_value


def test_the_margin_fades_from_the_first_evaluation_that_reaches_the_teacher(tmp_path):
    model = Rainbow("PointCloudPolicy", _env(), aux_gain_labels="peek", aux_margin_coef=2.0,
                    aux_margin_fade_score=100.0, aux_margin_fade_steps=50, **TINY)
    model.num_timesteps = 10
    model.on_evaluation(99.9)
    assert model.margin_fade_start is None and model.margin_weight == 2.0
    model.on_evaluation(100.0)
    assert model.margin_fade_start == 10
    for t, weight in [(10, 2.0), (35, 1.0), (50, 0.4), (60, 0.0), (1000, 0.0)]:  # 2 * (1 - (t - 10) / 50)
        model.num_timesteps = t
        assert model.margin_weight == pytest.approx(weight)
    model.on_evaluation(500.0)  # a later evaluation restarts nothing
    assert model.margin_fade_start == 10
    model.save(tmp_path / "m.zip")
    loaded = Rainbow.load(tmp_path / "m.zip", env=_env())
    assert loaded.margin_fade_start == 10 and loaded.margin_weight == 0.0
    # faded out, with no gain head: no more peeks (no labels) and no margin term, the weight logged as 0
    n0 = loaded.replay_buffer.pos
    loaded.learn(60, reset_num_timesteps=False)
    assert np.isnan(loaded.replay_buffer.gains[n0: loaded.replay_buffer.pos]).all()
    assert loaded.logger.name_to_value["train/aux_margin_weight"] == 0.0
    assert "train/aux_margin_loss" not in loaded.logger.name_to_value


def test_the_eval_callback_tells_the_model_its_score():
    from stable_baselines3.common.logger import configure

    from sb3_pointcloud.callbacks import MaskedEvalCallback

    model = Rainbow("PointCloudPolicy", _env(), aux_gain_labels="peek", aux_margin_coef=1.0,
                    aux_margin_fade_score=-1.0, **TINY)  # any score reaches it
    model.set_logger(configure(None, []))
    model.num_timesteps = 42
    cb = MaskedEvalCallback(_env(n_envs=1), n_eval_episodes=1, eval_freq=1, verbose=0)
    cb.init_callback(model)
    cb.n_calls = 1
    cb._on_step()
    assert model.margin_fade_start == 42


def test_the_margin_until_teaches_only_the_first_share_of_each_episode(tmp_path):
    # Real observations at known steps t of a 10-step episode: with aux_margin_until=0.3 the rows of
    # t = 0, 1, 2 are taught and the later ones are left to TD; the loss is the formula's over those rows.
    env = _env(n_envs=1, time_feature=True, time_horizon=10)
    model = Rainbow("PointCloudPolicy", env, aux_gain_labels="peek", aux_margin_coef=1.0, aux_margin_until=0.3,
                    **TINY)
    obs = [env.reset()[0]]
    for _ in range(9):
        legal = np.flatnonzero(env.env_method("action_masks")[0])
        obs.append(env.step(np.array([legal[0]]))[0][0])
    obs_t = th.as_tensor(np.stack(obs))
    rows = model._margin_rows(obs_t)
    assert rows.tolist() == [t < 3 for t in range(10)]
    gen = th.Generator().manual_seed(1)
    logits = th.randn(10, 6, 11, generator=gen) * 2
    gains = th.rand(10, 6, generator=gen) * 5
    q = (logits.softmax(-1) * model.q_net.support).sum(-1).numpy()
    got = float(model._margin_loss(logits, gains, rows))
    assert got == pytest.approx(_reference(q[:3], gains.numpy()[:3], 5.0, dz=10.0), rel=1e-5)
    assert float(model._margin_loss(logits[3:], gains[3:], rows[3:])) == 0.0
    # the whole episode by default, and the switch survives a save
    plain = Rainbow("PointCloudPolicy", env, aux_gain_labels="peek", aux_margin_coef=1.0, **TINY)
    assert plain._margin_rows(obs_t) is None
    model.learn(40)
    assert "train/aux_margin_loss" in model.logger.name_to_value
    model.save(tmp_path / "m.zip")
    assert Rainbow.load(tmp_path / "m.zip", env=env).aux_margin_until == 0.3


def test_the_margin_until_needs_the_time_in_the_observation():
    with pytest.raises(ValueError, match=r"aux_margin_until=0.5 reads the time left from the observation: it needs "
                                         r"the env's time_feature=True"):
        Rainbow("PointCloudPolicy", _env(n_envs=1), aux_margin_coef=1.0, aux_margin_until=0.5, **TINY)


@pytest.mark.parametrize("kw, match", [
    ({"aux_margin_coef": 1.0, "aux_margin_fade_score": "300"},
     "aux_margin_fade_score must be a finite number or None, got '300'"),
    ({"aux_margin_coef": 1.0, "aux_margin_fade_score": float("nan")}, "aux_margin_fade_score must be a finite number"),
    ({"aux_margin_coef": 1.0, "aux_margin_fade_score": 300.0, "aux_margin_fade_steps": 0},
     "aux_margin_fade_steps must be an integer >= 1, got 0"),
    ({"aux_margin_coef": 1.0, "aux_margin_fade_score": 300.0, "aux_margin_fade_steps": 2.5},
     "aux_margin_fade_steps must be an integer >= 1, got 2.5"),
    ({"aux_margin_fade_score": 300.0}, r"aux_margin_fade_score=300.0 fades the margin loss, which is off"),
    ({"aux_margin_coef": 1.0, "aux_margin_until": 0.0}, r"aux_margin_until must be a share of the episode in \(0, 1\] "
                                                      r"or None, got 0.0"),
    ({"aux_margin_coef": 1.0, "aux_margin_until": 1.5}, r"aux_margin_until must be a share .* got 1.5"),
    ({"aux_margin_coef": 1.0, "aux_margin_until": "0.2"}, r"aux_margin_until must be a share .* got '0.2'"),
    ({"aux_margin_until": 0.2}, r"aux_margin_until=0.2 limits the margin loss, which is off"),
    ({"aux_margin_coef": -1.0}, "aux_margin_coef must be a finite number >= 0, got -1.0"),
    ({"aux_margin_coef": float("inf")}, "aux_margin_coef must be a finite number >= 0"),
    ({"aux_margin_coef": True}, "aux_margin_coef must be a finite number >= 0"),
    ({"aux_margin": "5"}, "aux_margin must be a finite number >= 0, got '5'"),
    ({"aux_margin_coef": 1.0, "aux_gain_coef": 1.0, "aux_gain_labels": "reward"},
     "aux_margin_coef > 0 needs aux_gain_labels='peek'"),
])
def test_bad_margin_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, **kw})
