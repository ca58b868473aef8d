"""The `study` command: a grid of training runs as one Optuna study, shared, killed and resumed.

The runs are tiny (a 40 x 24 sensor, 20-step episodes, a narrow net), so each trial takes
seconds; what is checked is the bookkeeping: every grid point once, a killed worker's point
run again, the report built from the storage alone.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sb3_pointcloud import study as st
from sb3_pointcloud import study_report as sr

TINY_STUDY = ["--env-kwargs", "sensor_resolution:(40,24)", "max_points:256", "max_episode_steps:20",
              "--widths", '{"k": 10, "embed_dim": 8, "block_dims": [16, 16], "attn_dim": 16}',
              "-params", "learning_starts:40", "buffer_size:1000", "target_update_interval:50",
              "--eval-freq", "60", "--eval-episodes", "1", "--protocol-episodes", "2", "--protocol-steps", "10"]


def _study(tmp_path, *extra, n="150", archs=("Cs32h1", "Cs32h2"), seeds=("0",)):
    return [sys.executable, "-m", "sb3_pointcloud", "study", "--study-dir", str(tmp_path / "study"), "--archs", *archs,
            "--seeds", *seeds, "-n", n, *TINY_STUDY, *extra]


def _load(tmp_path, name="arch-study"):
    import optuna

    storage = st.open_storage(None, str(tmp_path / "study"), 60, 300, 3)
    return optuna.load_study(study_name=name, storage=storage)


@pytest.mark.slow
def test_two_workers_share_one_journal_and_the_report_reads_it(tmp_path):
    procs = [subprocess.Popen(_study(tmp_path), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[-2000:] for o in outs]
    study = _load(tmp_path)
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert sorted(t.params["arch"] for t in done) == ["Cs32h1", "Cs32h2"]  # each grid point once
    for t in done:
        assert len(t.user_attrs["finals"]) == 2 and t.value == pytest.approx(np.mean(t.user_attrs["finals"]))
        assert t.user_attrs["curve"]["eval_steps"] == [60, 120] and t.user_attrs["curve"]["train_steps"]
        assert 0 < t.user_attrs["train_cpu_seconds"] and t.user_attrs["torch_threads"] >= 1
        run = tmp_path / "study" / "runs" / st.grid_key(t.params)
        assert json.loads((run / "result.json").read_text())["finals"] == t.user_attrs["finals"]
        assert not (run / "checkpoint").exists()  # a finished point keeps its model, not its buffer
    out = subprocess.run([sys.executable, "-m", "sb3_pointcloud", "study-report", "--study-dir", str(tmp_path / "study")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads((tmp_path / "study" / "report.json").read_text())
    assert set(report["archs"]) == {"Cs32h1", "Cs32h2"} and set(report["baselines"]) == {"random", "greedy"}
    claim3 = next(c for c in report["claims"] if c["id"] == 3)
    assert "p" in claim3["tests"][0] and claim3["tests"][0]["verdict"] == "too few seeds (needs 3)"  # 1 seed
    assert claim3["tests"][1]["verdict"] == "not run"  # no Cs32h8 in this grid
    assert (tmp_path / "study" / "claim_3.png").stat().st_size > 5000
    # A finished grid: a new worker has nothing to do.
    again = subprocess.run(_study(tmp_path), cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "all 2 grid points are done" in again.stdout


def kill_mid_trial_and_rerun(tmp_path, *storage, load=None):
    """Start a worker, SIGKILL it after its first checkpoint, rerun past the grace period; return the trials."""
    cmd = _study(tmp_path, *storage, "--heartbeat", "1", "--grace-period", "3", n="2000", archs=("Cs32h1",))
    load = load or (lambda: _load(tmp_path))
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = tmp_path / "study" / "runs" / "arch=Cs32h1,seed=0" / "checkpoint" / "SearchCoverage-v0.zip"
    deadline = time.time() + 300
    while not checkpoint.exists():  # the first checkpoint (at 500 of 2000 steps) is written
        assert proc.poll() is None and time.time() < deadline, "the worker ended before its first checkpoint"
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    (killed,) = load().trials
    assert killed.state.name == "RUNNING"  # nobody told the storage
    time.sleep(4)  # past the grace period
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "Resuming at step" in out.stdout
    trials = load().trials
    assert [t.state.name for t in trials] == ["FAIL", "COMPLETE"]
    assert trials[1].system_attrs["failed_trial"] == trials[0].number  # Optuna's retry callback
    assert trials[1].system_attrs["grid_id"] == trials[0].system_attrs["grid_id"]
    assert trials[1].user_attrs["resumed_from"].endswith("checkpoint/SearchCoverage-v0.zip")
    evals = trials[1].user_attrs["curve"]["eval_steps"]  # the killed run's folder and the resumed one's
    assert len(trials[1].user_attrs["finals"]) == 2 and evals == sorted(evals) and evals[0] == 60 and evals[-1] > 1900
    return out


@pytest.mark.slow
def test_a_killed_workers_grid_point_runs_again_from_its_checkpoint(tmp_path):
    out = kill_mid_trial_and_rerun(tmp_path)
    assert "had no heartbeat" in out.stdout  # the journal's heartbeat files


def test_a_worker_with_other_settings_is_refused(tmp_path):
    import optuna

    storage = st.open_storage(None, str(tmp_path / "study"), 60, 300, 3)
    study = optuna.create_study(study_name="arch-study", storage=storage)
    study.set_user_attr("config", {"algo": "rainbow", "n_timesteps": 5})
    out = subprocess.run(_study(tmp_path), cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "other settings" in out.stderr and "n_timesteps" in out.stderr


@pytest.mark.parametrize("text, message", [
    ("gamma", "name=v1,v2"), ("arch=Cs32h1", "other than arch/seed"), ("gamma=0.9,0.9", "distinct"),
    ("1x=2", "hyperparameter name"),
])
def test_bad_factor_is_reported(text, message):
    with pytest.raises(ValueError, match=message):
        st.parse_factor(text)


def test_factor_values_are_literals_and_grid_keys_name_the_point():
    assert st.parse_factor("gamma=0.95,0.99") == ("gamma", [0.95, 0.99])
    assert st.parse_factor("exploration_fraction=0.1, 0.5") == ("exploration_fraction", [0.1, 0.5])
    assert st.grid_key({"seed": 2, "gamma": 0.9, "arch": "Cs32h1"}) == "arch=Cs32h1,seed=2,gamma=0.9"


def test_bad_study_settings_are_refused(tmp_path):
    for args, message in [(["--archs", "Cx32h1"], "arch"), (["--archs", "Cs32h1", "Cs32h1"], "distinct"),
                          (["--archs", "Cs32h1", "-n", "0"], "--n-timesteps must be >= 1")]:
        cmd = [sys.executable, "-m", "sb3_pointcloud", "study", "--study-dir", str(tmp_path / "s"), *args]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert out.returncode != 0 and message in out.stderr, (args, out.stderr[-500:])


def test_probability_of_improvement_by_hand():
    # Two layouts: X always beats Y on the first, always loses on the second -> 0.5; ties count half.
    x = np.array([[3.0, 0.0], [4.0, 1.0]])
    y = np.array([[1.0, 5.0], [2.0, 6.0]])
    assert sr.prob_improvement(x, y, reps=50)[0] == pytest.approx(0.5)
    assert sr.prob_improvement(x + 10, y, reps=50)[0] == pytest.approx(1.0)
    assert sr.prob_improvement(y, y, reps=50)[0] == pytest.approx(0.5)


def test_verdicts():
    assert sr.verdict(">", 0.6, 0.9) == "confirmed" and sr.verdict(">", 0.1, 0.4) == "contradicted"
    assert sr.verdict(">", 0.4, 0.7) == "inconclusive"
    assert sr.verdict("=", 0.3, 0.7) == "consistent" and sr.verdict("=", 0.6, 0.8) == "contradicted"


def test_claims_name_only_paper_archs():
    from sb3_pointcloud import PAPER_ARCHS

    for c in sr.CLAIMS:
        assert set(c["archs"]) <= set(PAPER_ARCHS)
        for x, y, metric, rel in c["tests"]:
            assert x in PAPER_ARCHS and (y in PAPER_ARCHS or y in sr.BASELINES) and rel in "><=" and metric


def test_stale_journal_trials_are_failed_and_queued_again(tmp_path):
    import optuna

    storage = st.open_storage(None, str(tmp_path), 60, 300, 3)
    study = optuna.create_study(study_name="s", storage=storage, sampler=optuna.samplers.GridSampler({"x": [1, 2]}))
    fresh, stale = study.ask(), study.ask()
    for t in (fresh, stale):
        t.suggest_categorical("x", [1, 2])
    os.makedirs(tmp_path / "heartbeats")
    (tmp_path / "heartbeats" / str(fresh._trial_id)).touch()
    beat = tmp_path / "heartbeats" / str(stale._trial_id)
    beat.touch()
    os.utime(beat, (time.time() - 100, time.time() - 100))
    assert st.fail_stale_journal_trials(study, str(tmp_path), grace=30, max_retry=1) == [stale.number]
    states = [t.state.name for t in study.trials]
    assert states == ["RUNNING", "FAIL", "WAITING"] and study.trials[2].params == study.trials[1].params
    assert not beat.exists()


def test_grid_points_come_arch_by_arch_in_the_order_given(tmp_path):
    import optuna

    space = {"arch": ["Ss0s0h8", "Cs32h1"], "seed": [2, 0], "gamma": [0.99, 0.9]}
    study = optuna.create_study(sampler=st.ordered_grid_sampler(space))
    seen = []

    def objective(trial):
        seen.append(tuple(trial.suggest_categorical(k, v) for k, v in space.items()))
        return 0.0

    study.optimize(objective, n_trials=10)  # the sampler stops the study when the grid is done
    assert seen == [(a, s, g) for a in space["arch"] for s in space["seed"] for g in space["gamma"]]


def test_grid_order_holds_after_a_failed_trial_and_its_retry():
    """A failure and its retry use two trial numbers for one point; the order must not shift
    (Optuna's GridSampler maps trial n to point n, and would run the points it skipped last)."""
    import optuna
    from optuna.storages import RetryFailedTrialCallback

    space = {"arch": ["Cs32h1", "Cs32h8", "Cs256s128h1"], "seed": [0, 1]}
    study = optuna.create_study(sampler=st.ordered_grid_sampler(space))
    seen, retry = [], RetryFailedTrialCallback(max_retry=1)

    def objective(trial):
        seen.append((trial.suggest_categorical("arch", space["arch"]), trial.suggest_categorical("seed", space["seed"])))
        if len(seen) == 2:
            raise RuntimeError("killed")  # the second point fails once
        return 0.0

    def requeue(study, trial):
        if trial.state.name == "FAIL":
            retry(study, trial)

    study.optimize(objective, n_trials=7, callbacks=[requeue], catch=(RuntimeError,))
    grid = [(a, s) for a in space["arch"] for s in space["seed"]]
    assert seen == [grid[0], grid[1], grid[1], *grid[2:]]


def test_two_trials_that_raced_for_one_point_leave_it_to_exactly_one():
    """Two workers' samplers that read the storage at once both take the first free point; the
    earlier trial keeps it, the later yields (before, each yielded to the other and both were
    pruned, so a study on PostgreSQL could end with no point run)."""
    import optuna

    from sb3_pointcloud.study.worker import _holder

    study = optuna.create_study()
    first, second = study.ask(), study.ask()
    for trial in (first, second):  # what the sampler wrote in both, having read no grid_id in the other
        study._storage.set_trial_system_attr(trial._trial_id, "grid_id", 0)
    assert _holder(study, first) is None and _holder(study, second) == first.number
    study.tell(first, 1.0)
    third = study.ask()
    study._storage.set_trial_system_attr(third._trial_id, "grid_id", 0)
    assert _holder(study, third) == first.number  # a complete point is held whatever the numbers
    other = study.ask()
    study._storage.set_trial_system_attr(other._trial_id, "grid_id", 1)
    assert _holder(study, other) is None


def _run(arch, seed, finals, evals):
    return {"params": {"arch": arch, "seed": seed}, "finals": finals, "aucs": [f / 2 for f in finals],
            "curve": {"eval_steps": [1, 2], "eval_mean": evals, "train_steps": [1, 2], "train_return_ema99": evals},
            "train_seconds": 60.0}


def test_report_verdicts_on_hand_made_runs():
    runs = {"Cs32h1": [_run("Cs32h1", s, [100.0 + s, 90.0], [10.0, 20.0]) for s in range(3)],
            "Cs32h8": [_run("Cs32h8", s, [100.0 + s, 90.0], [30.0, 40.0]) for s in range(3)],
            "Cs256s128h1": [_run("Cs256s128h1", 0, [1.0, 1.0], [1.0, 1.0])]}
    runs["Cs32h1"][0]["train_cpu_seconds"] = 120.0
    baselines = {"random": {"finals": [50.0, 95.0], "aucs": [25.0, 40.0]}}
    config = {"algo": "rainbow", "env": "SearchCoverage-v0", "n_timesteps": 10, "widths": {}, "protocol_episodes": 2,
              "protocol_steps": 10}
    report = sr.build_report(config, runs, baselines)
    tests = {(c["id"], t["x"], t["y"], t["metric"]): t for c in report["claims"] for t in c["tests"]}
    # Cs32h1 beats random on layout 0 in every run, loses on layout 1: P = 0.5, inconclusive.
    t = tests[(3, "Cs32h1", "random", "final")]
    assert t["p"] == pytest.approx(0.5) and t["verdict"] == "inconclusive"
    # Eight heads' masked evaluations are higher in every run: P = 1, confirmed; finals equal: consistent.
    assert tests[(2, "Cs32h8", "Cs32h1", "learning")]["p"] == pytest.approx(1.0)
    assert tests[(2, "Cs32h8", "Cs32h1", "learning")]["verdict"] == "confirmed"
    assert tests[(2, "Cs32h8", "Cs32h1", "final")]["verdict"] == "consistent"
    # Learning is scored per evaluation step: ahead at the first, behind at the second: P = 0.5.
    runs["Cs32h8"] = [_run("Cs32h8", s, [100.0 + s, 90.0], [30.0, 5.0]) for s in range(3)]
    t = {(c["id"], t["x"], t["metric"]): t for c in sr.build_report(config, runs, baselines)["claims"] for t in c["tests"]}
    assert t[(2, "Cs32h8", "learning")]["p"] == pytest.approx(0.5)
    assert t[(2, "Cs32h8", "learning")]["verdict"] == "inconclusive"
    assert tests[(1, "Cs256s128h1", "Ss512s512h1", "final")]["verdict"] == "not run"
    assert report["archs"]["Cs32h1"]["final_per_seed"] == [95.0, 95.5, 96.0]
    assert report["archs"]["Cs32h1"]["train_cpu_minutes_per_run"] == pytest.approx(2.0)  # only seed 0 recorded it
    assert report["archs"]["Cs32h8"]["train_cpu_minutes_per_run"] is None
    assert "| Cs32h8 | 3 |" in sr.markdown(report)


@pytest.mark.parametrize("extra, message", [
    (["--algo", "nosuch"], r"--algo must be one of \['masked_dqn', 'masked_qrdqn', 'rainbow'\], got 'nosuch'"),
    (["--env", "NoSuchEnv-v0"], "no section for env 'NoSuchEnv-v0'"),
    (["--env-kwargs", "sensor_resolution:(40,24)", "max_points:256", "n_targets:-1"], "--env 'SearchCoverage-v0' with --env-kwargs"),
    (["--env-kwargs", "sensor_resolution:(40,24)", "max_points:256", "colour:1"], "--env-kwargs"),
    (["--factor", "gamma="], "--factor gamma=''"),
    (["--factor", "no_such_hyperparameter=1,2"], "--factor no_such_hyperparameter=1"),
    (["--widths", '{"k": 0}'], "--widths"),
    (["--grace-period", "-1"], "--grace-period must be >= 1, got -1"),
    (["--heartbeat", "0"], "--heartbeat must be >= 1"),
    (["--heartbeat", "60", "--grace-period", "30"], r"--grace-period \(30 s\) must exceed --heartbeat \(60 s\)"),
    (["--max-retry", "-2"], "--max-retry must be >= 0"),
    (["--n-trials", "0"], "--n-trials must be >= 1"),
    # -params and --seeds are checked before they are stored (a stored typo locked the study)
    (["-params", "gamma:5"], "gamma must be <= 1.0, got 5"),
    (["-params", "learning_rate:-1"], "learning_rate must be > 0.0, got -1"),
    (["-params", "gamma:(("], r"-params gamma:\(\(: not a Python value"),
    (["-params", "gamma"], "-params expects key:value items, got 'gamma'"),
    (["--seeds", "-1"], "--seeds must be whole numbers >= 0, got -1"),
])
def test_a_typo_is_refused_before_the_study_stores_its_settings(tmp_path, extra, message):
    import re

    from sb3_pointcloud.cli import main

    cmd = _study(tmp_path, *extra)[3:]  # the argv after `python -m sb3_pointcloud`
    with pytest.raises(SystemExit) as exc:
        main(cmd)
    assert re.search(message, str(exc.value)), str(exc.value)
    assert not os.path.exists(tmp_path / "study" / "journal.log")  # nothing stored: the fixed command runs


@pytest.mark.parametrize("factor", ["buffer_size=1000,2000", "learning_starts=0,100", "gamma=0.9,0.99"])
def test_valid_factors_pass_the_check_before_the_study(factor):
    """buffer_size and learning_starts as factors were refused with "multiple values" (a regression)."""
    import argparse

    from sb3_pointcloud import study as study_cli

    parser = argparse.ArgumentParser()
    study_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["study", "--study-dir", "unused", "--archs", "Cs32h1", "--seeds", "0", "-n", "100",
                              *TINY_STUDY, "--factor", factor])
    config = st.study_config(args)
    st.check_study_config(config)  # builds a model for every factor value: no error
    name, values = st.parse_factor(factor)
    assert config["factors"] == {name: values}
