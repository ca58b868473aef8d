"""Hostile input, round three (issue 45): tables of exact outcomes, and properties over arbitrary
text where a parser or a file format takes it (hypothesis). Each case names the input in its
message, or shows that the data survives."""

import json
import os
import re
import string
from urllib.parse import quote

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


# ----------------------------------------------------------------------------- passwords
@FAST
@given(user=st.text(string.ascii_lowercase, min_size=1, max_size=8),
       password=st.text(string.ascii_letters + string.digits + "!#$%^&*()-_=+[]{};:,.<>?~", min_size=6, max_size=24)
       .filter(lambda p: any(c in p for c in string.digits + "!#$%^&*()-_=+[]{};:,.<>?~")),
       host=st.text(string.ascii_lowercase, min_size=1, max_size=8))
def test_redact_never_lets_a_url_password_through(user, password, host):
    from sb3_pointcloud.credentials import redact

    text = f"--storage postgresql://{user}:{password}@{host}:5432/db and more"
    out = redact(text)
    assert password not in out and f"postgresql://{user}:***@{host}:5432/db" in out


@FAST
@given(password=st.text(st.characters(min_codepoint=33, max_codepoint=0x24F), min_size=1, max_size=20))
def test_a_url_encoded_password_of_any_text_reaches_pgpassword_decoded(password, monkeypatch):
    from sqlalchemy.engine import make_url

    from sb3_pointcloud.credentials import hide_storage_passwords

    monkeypatch.delenv("PGPASSWORD", raising=False)
    url = f"postgresql://ana:{quote(password, safe='')}@db:5432/runs"
    out = hide_storage_passwords(["--storage", url])
    assert os.environ["PGPASSWORD"] == password == make_url(url).password
    assert out == ["--storage", "postgresql://ana@db:5432/runs"]


# ----------------------------------------------------------------------------- parsers of text
@FAST
@given(items=st.lists(st.text(max_size=30), max_size=4))
def test_env_kwargs_text_is_parsed_or_refused_with_its_flag(items):
    from sb3_pointcloud.experiment import parse_kwargs

    try:
        out = parse_kwargs(items)
    except SystemExit as err:
        assert "--env-kwargs expects key:value" in str(err)
    else:
        assert set(out) == {i.split(":", 1)[0] for i in items}


@FAST
@given(text=st.text(max_size=40))
def test_a_factor_is_parsed_or_refused_with_a_value_error(text):
    from sb3_pointcloud.study import parse_factor

    try:
        name, values = parse_factor(text)
    except ValueError as err:
        assert "--factor" in str(err)
    else:
        assert text.startswith(name) and len(values) == len(set(map(repr, values))) >= 1


@FAST
@given(text=st.text(max_size=30))
def test_a_planner_name_is_a_rule_or_refused_with_the_choices(text):
    from sb3_pointcloud.planner import PLANNERS, Rule, parse_rule

    try:
        rule = parse_rule(text)
    except ValueError as err:
        assert f"unknown planner {text!r}" in str(err) and all(n in str(err) for n in PLANNERS)
    else:
        assert isinstance(rule, Rule) and rule.value >= 0


@FAST
@given(masks=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=6, max_size=6))
def test_masks_are_legal_only_where_they_say_1(masks):
    from sb3_pointcloud.masks import validate_masks

    arr = np.array(masks, dtype=np.float32)
    try:
        out = validate_masks(arr, 6, 1)
    except ValueError as err:
        assert "action_masks" in str(err)
        assert not (np.isin(arr, (0.0, 1.0)).all() and (arr == 1).any())  # a real mask is never refused
    else:
        assert np.isin(arr, (0.0, 1.0)).all() and (out[0] == (arr == 1)).all()


# ----------------------------------------------------------------------------- the journal
def _journal(tmp_path, n=4):
    import optuna

    from sb3_pointcloud.study import open_storage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name="s", storage=open_storage(None, str(tmp_path), 60, 300, 3))
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=n)
    return os.path.join(str(tmp_path), "journal.log")


def _finished(lines: list[bytes]) -> set[int]:
    done = set()
    for line in lines:
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and rec.get("op_code") == 6 and rec.get("state") == 1:
            done.add(rec["trial_id"])
    return done


def _complete_after_repair(tmp_path):
    import optuna

    from sb3_pointcloud.study import open_storage

    study = optuna.load_study(study_name="s", storage=open_storage(None, str(tmp_path), 60, 300, 3))
    return {t._trial_id for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0.0, 1.0))
def test_a_journal_cut_anywhere_keeps_every_trial_whose_finish_was_written_whole(tmp_path_factory, cut):
    import warnings

    tmp = tmp_path_factory.mktemp("j")
    path = _journal(tmp)
    raw = open(path, "rb").read()
    first = raw.index(b"\n") + 1  # the study's own creation survives (without it there is no study)
    at = first + int(cut * (len(raw) - first))
    with open(path, "wb") as f:
        f.write(raw[:at])
    whole = raw[:at].split(b"\n")
    if not raw[:at].endswith(b"\n"):  # the last piece is whole only if it is the full line
        tail = whole.pop()
        full = raw[: raw.find(b"\n", at) if raw.find(b"\n", at) >= 0 else len(raw)].split(b"\n")[-1]
        if tail == full:
            whole.append(tail)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert _complete_after_repair(tmp) == _finished(whole)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(where=st.floats(0.0, 1.0), junk=st.binary(min_size=1, max_size=40).filter(lambda b: b"\n" not in b))
def test_a_junk_line_anywhere_is_refused_or_dropped_and_no_finished_trial_is_lost(tmp_path_factory, where, junk):
    import warnings

    tmp = tmp_path_factory.mktemp("j")
    path = _journal(tmp)
    lines = open(path, "rb").read().split(b"\n")[:-1]
    want = _finished(lines)
    i = int(where * len(lines))
    with open(path, "wb") as f:
        f.write(b"\n".join(lines[:i] + [junk] + lines[i:]) + b"\n")
    before = open(path, "rb").read()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            got = _complete_after_repair(tmp)
        except ValueError as err:  # refused, with the line, and nothing changed
            assert f"line {i + 1}" in str(err) and open(path, "rb").read() == before
            return
    assert got == want


# ----------------------------------------------------------------------------- typed settings
TRAIN_CASES = [
    ({"n_timesteps": 0}, "-n/--n-timesteps must be >= 1, got 0"),
    ({"n_timesteps": -5}, "-n/--n-timesteps must be >= 1, got -5"),
    ({"n_timesteps": 2.5}, "-n/--n-timesteps must be a whole number, got 2.5"),
    ({"n_timesteps": True}, "-n/--n-timesteps must be a whole number, got True"),
    ({"seed": -2}, "--seed must be >= -1, got -2"),
    ({"seed": "1"}, "--seed must be a whole number, got '1'"),
    ({"eval_freq": -3}, "--eval-freq must be >= -1, got -3"),
    ({"eval_episodes": 0}, "--eval-episodes must be >= 1, got 0"),
    ({"num_threads": 0}, "--num-threads must be >= 1, or -1 for torch's default, got 0"),
    ({"num_threads": -4}, "--num-threads must be >= -1, got -4"),
    ({"conf_file": "no/such.yml"}, "--conf-file 'no/such.yml': no such file"),
    ({"conf_file": "x.yml", "preset": "plain-td"}, "--preset / --arch apply to our shipped configs"),
    ({"conf_file": "x.yml", "arch": "Cs32h1"}, "--preset / --arch apply to our shipped configs"),
    ({"trained_agent": "missing.zip"}, "-i 'missing.zip': no such model file"),
    ({"trained_agent": "model.pkl"}, "-i 'model.pkl': no such model file"),
    ({"zoo": {"track": True}}, "--track (Weights & Biases) is not supported"),
]


@pytest.mark.parametrize("kw, message", TRAIN_CASES, ids=[str(k) for k, _ in TRAIN_CASES])
def test_a_train_config_is_checked_before_anything_runs(kw, message, tmp_path, monkeypatch):
    from sb3_pointcloud.experiment import TrainConfig

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match=re.escape(message)):
        TrainConfig(**kw).check()


def test_a_train_config_from_argv_reads_every_form_once():
    from sb3_pointcloud.experiment import TrainConfig

    config = TrainConfig.from_argv(["--algo=masked_dqn", "--env", "SearchCoverage-v0", "-n", "10", "-n", "20",
                                    "--seed=3", "--save-freq", "7", "-params", "gamma:0.9", "--preset", "plain-td"])
    assert (config.algo, config.n_timesteps, config.seed, config.preset) == ("masked_dqn", 20, 3, "plain-td")
    assert config.hyperparams == {"gamma": 0.9} and config.zoo == {"save_freq": 7}


def test_train_runs_one_torch_thread_unless_asked():
    """The command picks its threads (one: docs/results.md), the zoo's -1 still gives torch's."""
    from sb3_pointcloud.experiment import TrainConfig

    assert TrainConfig.from_argv(["--env", "SearchCoverage-v0"]).num_threads == 1
    assert TrainConfig().num_threads == 1
    assert TrainConfig.from_argv(["--env", "SearchCoverage-v0", "--num-threads", "-1"]).num_threads == -1


# ----------------------------------------------------------------------------- report and main job
def _write_eval(folder, agents, episodes=2, steps=3):
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "episodes.csv"), "w") as f:
        f.write("agent,episode,seed,step,points,targets,floor\n")
        for a in agents:
            for e in range(episodes):
                for t in range(steps + 1):
                    f.write(f"{a},{e},{e},{t},{t * 10},0,{t * 10}\n")


def test_report_refusals_name_what_is_wrong(tmp_path):
    from sb3_pointcloud.report import report

    _write_eval(tmp_path / "a", ["greedy", "m/seed0"])
    _write_eval(tmp_path / "b", ["m/seed1"], steps=5)
    _write_eval(tmp_path / "c", ["m/seed0"])
    (tmp_path / "empty").mkdir()
    cases = [
        ([tmp_path / "empty"], {}, "holds no episodes.csv"),
        ([tmp_path / "a"], {"reference": "lookahead-2"}, "reference 'lookahead-2' is not among the agents"),
        ([tmp_path / "a"], {"models": ("*nothing*",)}, "match no agent"),
        ([tmp_path / "a", tmp_path / "b"], {}, "different episode counts or lengths"),
        ([tmp_path / "a", tmp_path / "c"], {}, "agent 'm/seed0' appears in more than one folder"),
    ]
    for paths, kw, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            report([str(p) for p in paths], str(tmp_path / "out"), **kw)
    text = report([str(tmp_path / "a")], str(tmp_path / "out"))
    assert "| agent | step 3 | area |" in text and "| m/seed0 | 30.0 | 20.0 |" in text  # steps past the run: none


@pytest.mark.parametrize("kw, message", [
    ({"seeds": []}, "seeds must be distinct whole numbers >= 0, got []"),
    ({"seeds": [0, 0]}, "seeds must be distinct whole numbers >= 0, got [0, 0]"),
    ({"seeds": [-1]}, "seeds must be distinct whole numbers >= 0, got [-1]"),
    ({"seeds": [0], "steps": 0}, "steps and episodes must be >= 1, got steps=0, episodes=100"),
    ({"seeds": [0], "episodes": 0}, "steps and episodes must be >= 1, got steps=50000, episodes=0"),
    ({"seeds": [0], "jobs": -1}, "jobs must be >= 1, got -1"),
    ({"seeds": [0], "preset": "nosuch"}, "no preset 'nosuch' for 'SearchCoverage-v0'"),
])
def test_main_job_refuses_bad_settings_before_it_starts(kw, message, tmp_path):
    from sb3_pointcloud.main_job import main_job

    with pytest.raises(ValueError, match=re.escape(message)):
        main_job(out=str(tmp_path / "job"), **kw)
    assert not (tmp_path / "job").exists()


def test_main_job_will_not_mix_two_budgets_in_one_folder(tmp_path):
    from sb3_pointcloud.main_job import _check_job

    _check_job(str(tmp_path), 6000, 100)
    _check_job(str(tmp_path), 6000, 100)  # the same job: resumes
    with pytest.raises(ValueError, match="holds a main job with {'steps': 6000, 'episodes': 100}, not"):
        _check_job(str(tmp_path), 50000, 100)
    with pytest.raises(ValueError, match="holds a main job with {'steps': 6000, 'episodes': 100}, not"):
        _check_job(str(tmp_path), 6000, 100, "lean")  # nor a preset's seeds among the default's


def test_main_job_trains_a_preset_for_its_own_steps(tmp_path, monkeypatch):
    """--preset: each seed's train command names the preset, and the steps are the section's."""
    import yaml

    from sb3_pointcloud import main_job as mj
    from sb3_pointcloud.zoo import config_path

    with open(config_path("rainbow")) as fh:
        want = int(float(yaml.safe_load(fh)["lean-SearchCoverage-v0"]["n_timesteps"]))
    assert mj.config_steps("lean") == want != mj.config_steps() == 50_000
    calls = []
    monkeypatch.setattr(mj, "run_logged", lambda cmd, log: calls.append(cmd) or {"user_s": 1.0, "sys_s": 0.0,
                                                                                   "wall_s": 1.0})
    mj.Seed(str(tmp_path), 3, want, "lean").train()
    (cmd,) = calls
    assert cmd[cmd.index("--preset") + 1] == "lean" and cmd[cmd.index("-n") + 1] == str(want)
    calls.clear()
    mj.Seed(str(tmp_path / "default"), 3, 50_000).train()
    assert "--preset" not in calls[0]


# ----------------------------------------------------------------------------- registries and files
@pytest.mark.parametrize("name, walls, message", [
    ("", lambda: np.ones((3, 3), bool), "a scene name must be a non-empty string"),
    ("one_room", lambda: np.ones((3, 3), bool), "scene 'one_room' is already registered"),
    ("flat", lambda: np.ones(9, bool), "walls() must give a 2-D bool grid"),
    ("ints", lambda: np.ones((5, 5), int), "walls() must give a 2-D bool grid"),
    ("tiny", lambda: np.ones((2, 2), bool), "at least 3 x 3"),
    ("open", lambda: np.zeros((5, 5), bool), "closed border"),
])
def test_bad_scenes_are_refused(name, walls, message):
    from search_coverage_envs.scene import SCENES, register_scene

    before = dict(SCENES)
    with pytest.raises(ValueError, match=re.escape(message)):
        register_scene(name, walls)
    assert SCENES == before


@pytest.mark.parametrize("name, message", [("", "a baseline name must be a non-empty string"),
                                           ("m.zip", "that is not a .zip path"),
                                           ("greedy", "baseline 'greedy' is already registered")])
def test_bad_baseline_names_are_refused(name, message):
    from sb3_pointcloud.baselines import BASELINES, register_baseline

    before = dict(BASELINES)
    with pytest.raises(ValueError, match=re.escape(message)):
        register_baseline(name, lambda env, seed: None)
    assert BASELINES == before


def test_a_stage_with_an_undeclared_file_replaces_nothing(tmp_path):
    from sb3_pointcloud.io import staged_folder

    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("old")
    with pytest.raises(RuntimeError, match=r"does not declare: \['stray.txt'\]"):
        with staged_folder(str(out), ("summary.json",)) as stage:
            open(os.path.join(stage, "summary.json"), "w").write("new")
            open(os.path.join(stage, "stray.txt"), "w").write("?")
    assert (out / "summary.json").read_text() == "old" and os.listdir(out) == ["summary.json"]
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".out.tmp")]


def test_a_model_is_not_saved_over_a_folder(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from sb3_pointcloud.presets import TINY_ENV, TINY_EXTRACTOR
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    venv = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**TINY_ENV)), n_envs=1, seed=0)
    model = Rainbow("PointCloudPolicy", venv, buffer_size=10, policy_kwargs={
        "features_extractor_kwargs": TINY_EXTRACTOR, "net_arch": [8], "n_atoms": 5})
    (tmp_path / "m.zip").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        model.save(tmp_path / "m.zip")


def test_the_planner_refuses_what_it_cannot_plan(tmp_path):
    from sb3_pointcloud.planner import SeenPlanner
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(sensor_resolution=(80, 48))
    with pytest.raises(ValueError, match="a planner needs a model of ours with Q-values, got object"):
        SeenPlanner(object(), env)


def test_stale_checkpoint_temps_of_earlier_runs_are_removed_and_fresh_ones_kept(tmp_path):
    """A kill during a save left checkpoint-*.tmp in the run's folder; the resumed run trains in the
    next run folder and now cleans its siblings too (only temps no save can still be writing)."""
    from sb3_pointcloud.callbacks import ResumableCheckpoint

    old_run, new_run = tmp_path / "rainbow" / "SearchCoverage-v0_1", tmp_path / "rainbow" / "SearchCoverage-v0_2"
    stale = old_run / "checkpoint-10000-1.tmp"
    fresh = old_run / "checkpoint-20000-2.tmp"
    for d in (stale, fresh, new_run):
        d.mkdir(parents=True)
    os.utime(stale, (1, 1))  # long ago
    cb = ResumableCheckpoint(save_freq=10)
    cb._folder = lambda: str(new_run / "checkpoint")
    cb._remove_stale_siblings()
    assert not stale.exists() and fresh.exists()


def test_evaluations_are_written_whole(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from sb3_pointcloud.callbacks import MaskedEvalCallback
    from sb3_pointcloud.presets import TINY_ENV, TINY_EXTRACTOR
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    def make():
        return make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**{**TINY_ENV, "max_episode_steps": 10})),
                            n_envs=1, seed=0)

    model = Rainbow("PointCloudPolicy", make(), buffer_size=200, learning_starts=10, batch_size=8, seed=0,
                    policy_kwargs={"features_extractor_kwargs": TINY_EXTRACTOR, "net_arch": [8], "n_atoms": 5})
    cb = MaskedEvalCallback(make(), eval_freq=20, n_eval_episodes=1, log_path=str(tmp_path), verbose=0)
    model.learn(60, callback=cb)
    data = np.load(tmp_path / "evaluations.npz")
    assert list(data["timesteps"]) == [20, 40, 60]
    assert sorted(os.listdir(tmp_path)) == ["evaluations.npz", "evaluations_cpu.json"]
