"""rl_zoo3 integration: subprocess runs of train, enjoy, optimize and resume on a tiny env."""

import argparse
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from sb3_pointcloud import zoo
from sb3_pointcloud.zoo import patched_zoo

TINY = ["--env", "SearchCoverage-v0", "--env-kwargs", "sensor_resolution:(40,24)", "max_points:192",
        "max_episode_steps:20"]
def _cli(args, cwd, timeout=600):
    out = subprocess.run([sys.executable, "-m", "sb3_pointcloud", *args], cwd=cwd, capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, (out.stdout[-3000:], out.stderr[-3000:])
    return out


def _small_params(algo):
    extra = {"masked_qrdqn": "n_quantiles=5, ", "rainbow": "n_atoms=11, "}.get(algo, "")
    return ["-params", "learning_starts:50", "buffer_size:2000", "batch_size:16",
            f"policy_kwargs:dict({extra}net_arch=[32], features_extractor_kwargs=dict(arch='Cs16h2', k=8, "
            f"embed_dim=16, block_dims=(32,), attn_dim=32))"]


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["masked_dqn", "masked_qrdqn", "rainbow"])
def test_zoo_train_then_enjoy(algo, tmp_path):
    _cli(["train", "--algo", algo, *TINY, "-n", "200", "--eval-freq", "100", "--eval-episodes", "1",
          "--save-freq", "100", "-f", "logs", "--seed", "1", *_small_params(algo)], tmp_path)
    run = tmp_path / "logs" / algo / "SearchCoverage-v0_1"
    assert (run / "SearchCoverage-v0.zip").exists() and (run / "rl_model_200_steps.zip").exists()
    assert (run / "0.monitor.csv").exists()
    # The zoo dumps its config as an OrderedDict, which only the unsafe loader reads.
    config = yaml.load((run / "SearchCoverage-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(config)["policy"] == "PointCloudPolicy"
    _cli(["enjoy", "--algo", algo, *TINY, "-f", "logs", "--exp-id", "1", "-n", "30", "--no-render"], tmp_path)
    if algo == "masked_dqn":
        _cli(["record-video", "--algo", algo, *TINY, "-f", "logs", "--exp-id", "1", "-n", "12", "-o", "videos"],
             tmp_path)
        (video,) = (tmp_path / "videos").glob("*.mp4")
        assert video.stat().st_size > 1000
        # two runs with the same zoo folder name get distinct labels; epsilon labels the models only
        import json
        import shutil

        other = tmp_path / "other" / algo / "SearchCoverage-v0_1"
        shutil.copytree(run, other)
        _cli(["evaluate", "--agents", "random", str(run / "SearchCoverage-v0.zip"), str(other / "SearchCoverage-v0.zip"),
              "--epsilon", "0.5", "--episodes", "2", "--steps", "5", "--out", "ev", "--no-progress",
              "--env-kwargs", *TINY[3:]], tmp_path)
        agents = json.loads((tmp_path / "ev" / "summary.json").read_text())["agents"]
        assert sorted(agents) == ["logs/masked_dqn/SearchCoverage-v0_1/SearchCoverage-v0 (eps=0.5)",
                                  "other/masked_dqn/SearchCoverage-v0_1/SearchCoverage-v0 (eps=0.5)", "random"]
        assert all(a["collisions"] == 0 for a in agents.values())


@pytest.mark.slow
def test_killed_run_resumes_from_its_checkpoint_and_replay_buffer(tmp_path):
    import pickle
    import signal
    import time

    ckpt = "[{'sb3_pointcloud.callbacks.ResumableCheckpoint': {'save_freq': 120}}]"
    args = ["train", "--algo", "masked_dqn", *TINY, "-f", "logs", "--eval-freq", "-1", *_small_params("masked_dqn"),
            f"callback:{ckpt}"]
    proc = subprocess.Popen([sys.executable, "-m", "sb3_pointcloud", *args, "-n", "100000", "--seed", "2"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    folder = tmp_path / "logs" / "masked_dqn" / "SearchCoverage-v0_1" / "checkpoint"
    deadline = time.time() + 300
    while not (folder / "replay_buffer.pkl").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
    time.sleep(3)  # let it train on past the checkpoint, then kill it without warning
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with open(folder / "replay_buffer.pkl", "rb") as f:
        saved = pickle.load(f).size()
    from sb3_pointcloud import MaskedDQN

    steps = MaskedDQN.load(folder / "model.zip", buffer_size=1).num_timesteps
    assert saved >= 120 and saved == steps, "a complete, consistent checkpoint survives the kill"
    # -n is the run's total: the resumed run trains the 60 steps it still owes, counting on
    # from the checkpoint (the zoo alone would restart the count, and with it the ε schedule).
    out = _cli([*args, "-n", str(saved + 60), "-i", str(folder / "model.zip"), "--save-replay-buffer", "--seed", "3"],
               tmp_path)
    assert f"Resuming at step {saved:,}" in out.stdout
    run2 = tmp_path / "logs" / "masked_dqn" / "SearchCoverage-v0_2"
    with open(run2 / "replay_buffer.pkl", "rb") as f:
        resumed = pickle.load(f).size()
    assert resumed == saved + 60, "the resumed run kept the checkpoint's transitions and added its own"
    assert MaskedDQN.load(run2 / "SearchCoverage-v0.zip", buffer_size=1).num_timesteps == saved + 60


@pytest.mark.slow
def test_two_trial_optimize_on_a_journal_storage(tmp_path):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    _cli(["train", "--algo", "rainbow", *TINY, "-n", "120", "-optimize", "--n-trials", "2", "--n-jobs", "1",
          "--sampler", "random", "--pruner", "none", "--storage", str(tmp_path / "study.log"), "--study-name", "s",
          "--eval-episodes", "1", "--n-evaluations", "1", "-params", "learning_starts:40", "buffer_size:1000"],
         tmp_path)
    study = optuna.load_study(study_name="s", storage=JournalStorage(JournalFileBackend(str(tmp_path / "study.log"))))
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 2
    assert {"learning_rate", "n_steps", "arch", "n_atoms", "target_update_interval"} <= set(done[0].params)


def test_shipped_configs_and_presets(tmp_path):
    for algo in zoo.ZOO_ALGOS:
        path = zoo.config_path(algo)
        assert os.path.exists(path)
        configs = yaml.safe_load(open(path))
        for env_id in ("SearchCoverage-v0", "SearchCoverage-Clutter-v0", "SearchCoverage-MultiRoom-v0"):
            assert isinstance(configs[env_id]["policy"], str)
    path = zoo.preset_config("rainbow", "SearchCoverage-v0", "paper", "Ss0s0h8", str(tmp_path))
    section = yaml.safe_load(open(path))["SearchCoverage-v0"]
    pk = eval(section["policy_kwargs"], dict(zoo.CONFIG_NAMES))  # noqa: S307 - the zoo evals it the same way
    assert pk["features_extractor_kwargs"]["arch"] == "Ss0s0h8" and pk["v_max"] == 415.0
    assert section["exploration_fraction"] * section["n_timesteps"] == pytest.approx(2e5, rel=1e-3)
    assert section["learning_starts"] == 15000
    with pytest.raises(ValueError, match="no preset 'nosuch'"):
        zoo.preset_config("rainbow", "SearchCoverage-v0", "nosuch", None, str(tmp_path))


def test_each_ablation_preset_is_the_default_with_its_own_change(tmp_path):
    """The ablations are YAML variants of the default (`--preset NAME`), each changing what it names."""
    default = zoo.config_section("rainbow", "SearchCoverage-v0")
    changed = {"plain-td": {"aux_gain_coef"}, "reward-labels": {"aux_gain_labels"}, "gamma-0.9": {"gamma"},
               "bootstrap-timeouts": {"replay_buffer_kwargs"}, "no-raster": {"policy_kwargs"},
               "raster-alone": {"policy_kwargs"}, "frontier-obs": {"env_kwargs"}, "gain-coef-4": {"aux_gain_coef"},
               "lr-5e-4": {"learning_rate"}, "n-step-1": {"n_steps"}, "n-step-20": {"n_steps"},
               "tf2-30k": {"n_timesteps", "train_freq"}, "ef20": {"exploration_fraction"},
               "ef80": {"exploration_fraction"}, "average-0.9995": {"callback"},
               "lean": {"n_timesteps", "train_freq", "batch_size", "double_q"}, "single-q": {"double_q"},
               "block-32": {"policy_kwargs"}, "fast": {"policy_kwargs", "double_q"}}
    names = {k[: -len("-SearchCoverage-v0")] for k in zoo.config_sections("rainbow")
             if k.endswith("-SearchCoverage-v0") and not k.startswith("paper")}
    assert names == set(changed)
    for name, keys in changed.items():
        section = yaml.safe_load(open(zoo.preset_config("rainbow", "SearchCoverage-v0", name, None, str(tmp_path))))
        section = section["SearchCoverage-v0"]
        assert {k for k in {*section, *default} if section.get(k) != default.get(k)} == keys, name


def test_patched_zoo_fills_the_zoo_only_inside_and_nests():
    from rl_zoo3 import exp_manager, hyperparams_opt
    from rl_zoo3.utils import ALGOS

    learn = exp_manager.ExperimentManager.learn
    with patched_zoo(), patched_zoo():
        assert ALGOS["rainbow"] is zoo.ZOO_ALGOS["rainbow"]
        assert "masked_qrdqn" in hyperparams_opt.HYPERPARAMS_SAMPLER
    assert "rainbow" not in ALGOS and "masked_qrdqn" not in hyperparams_opt.HYPERPARAMS_SAMPLER
    assert exp_manager.ExperimentManager.learn is learn


def test_importing_the_package_changes_nothing_in_rl_zoo3():
    code = (
        "import rl_zoo3, rl_zoo3.exp_manager as em, rl_zoo3.hyperparams_opt as ho\n"
        "from stable_baselines3.common.callbacks import EvalCallback\n"
        "from rl_zoo3.callbacks import TrialEvalCallback\n"
        "before = (dict(rl_zoo3.ALGOS), dict(ho.HYPERPARAMS_SAMPLER), em.ExperimentManager.learn)\n"
        "import sb3_pointcloud, sb3_pointcloud.zoo, sb3_pointcloud.cli, sb3_pointcloud.zoo.patches, search_coverage_envs\n"
        "assert (dict(rl_zoo3.ALGOS), dict(ho.HYPERPARAMS_SAMPLER), em.ExperimentManager.learn) == before\n"
        "assert em.EvalCallback is EvalCallback and em.TrialEvalCallback is TrialEvalCallback\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_a_moved_zoo_attribute_is_named(monkeypatch):
    from rl_zoo3 import exp_manager

    from sb3_pointcloud.zoo import ZooPatchError, check_zoo

    monkeypatch.delattr(exp_manager, "TrialEvalCallback")
    with pytest.raises(ZooPatchError, match="rl_zoo3.exp_manager.TrialEvalCallback"):
        check_zoo()


def _always_forward(model):
    """The model's unmasked argmax is always "forward"; its masked one goes forward, else turns."""
    import torch as th

    model.policy._predict = lambda obs, deterministic=True: th.zeros(len(obs), dtype=th.long)
    model._q_values = lambda obs: th.tensor([[1.0, 0.1, 0.2, 0.3, 0.5, 0.4]]).repeat(len(obs), 1)


def test_zoo_eval_callbacks_pass_masks(tmp_path):
    from rl_zoo3 import exp_manager
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN
    from sb3_pointcloud.callbacks import MaskedEvalCallback, MaskedTrialEvalCallback
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    with patched_zoo():
        assert exp_manager.EvalCallback is MaskedEvalCallback
        assert exp_manager.TrialEvalCallback is MaskedTrialEvalCallback
    kw = {"sensor_resolution": (40, 24), "max_points": 192, "max_episode_steps": 20}

    def make_env():
        # "raise": an illegal action executed in evaluation fails the test
        return make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw), on_illegal="raise"), seed=0)

    model = MaskedDQN("PointCloudPolicy", make_env(), buffer_size=10, learning_starts=0, seed=0, policy_kwargs=dict(
        net_arch=[16], features_extractor_kwargs=dict(arch="Cs16h2", k=8, embed_dim=8, block_dims=(16,), attn_dim=16)))
    model.set_logger(configure(None, []))
    _always_forward(model)

    def run(cb_class):
        cb = cb_class(make_env(), n_eval_episodes=2, eval_freq=1, verbose=0)
        cb.init_callback(model)
        cb.n_calls = 1
        cb._on_step()
        return cb

    cb = run(MaskedEvalCallback)
    assert cb.use_masking and cb.last_mean_reward > 0
    with pytest.raises(ValueError, match="illegal"):  # 20 steps forward in an 11-cell room hit the wall
        run(EvalCallback)


def _optimize_args(storage, n_trials):
    return ["train", "--algo", "masked_dqn", *TINY, "-n", "120", "-optimize", "--n-trials", str(n_trials),
            "--n-jobs", "1", "--sampler", "random", "--pruner", "none", "--storage", str(storage),
            "--study-name", "shared", "--eval-episodes", "1", "--n-evaluations", "1", "-params",
            "learning_starts:40", "buffer_size:1000", "--no-optim-plots"]


def _study(storage):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return optuna.load_study(study_name="shared", storage=JournalStorage(JournalFileBackend(str(storage))))


def _complete(study):
    import optuna

    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


@pytest.mark.slow
def test_two_workers_share_one_study(tmp_path):
    storage = tmp_path / "study.log"
    procs = [subprocess.Popen([sys.executable, "-m", "sb3_pointcloud", *_optimize_args(storage, 2), "--seed", str(i)],
                              cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=900)
        assert p.returncode == 0, err[-3000:]
    assert len(_complete(_study(storage))) == 4


@pytest.mark.slow
def test_killing_a_worker_mid_trial_loses_no_completed_trial(tmp_path):
    import signal
    import time

    storage = tmp_path / "study.log"
    proc = subprocess.Popen([sys.executable, "-m", "sb3_pointcloud", *_optimize_args(storage, 50)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline:
        if storage.exists() and len(_complete(_study(storage))) >= 1:
            break
        time.sleep(1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {t.number for t in _complete(_study(storage))}
    assert done, "the worker completed a trial before the kill"
    _cli(_optimize_args(storage, 1), tmp_path)  # the study stays usable
    after = {t.number for t in _complete(_study(storage))}
    assert done < after


@pytest.mark.slow
def test_subproc_vec_env_and_a_fresh_process_load(tmp_path):
    """Two env workers (the env pickles and its id resolves in them), then the model trained by
    the CLI loads in a fresh process: with plain DQN.load it predicts; with ours and masks, a
    CollisionFreeWrapper(on_illegal="raise") episode never sees an illegal action."""
    _cli(["train", "--algo", "masked_dqn", *TINY, "-n", "160", "--vec-env", "subproc", "--eval-freq", "-1",
          "-f", "logs", "--seed", "4", *_small_params("masked_dqn"), "n_envs:2"], tmp_path)
    model_zip = tmp_path / "logs" / "masked_dqn" / "SearchCoverage-v0_1" / "SearchCoverage-v0.zip"
    assert model_zip.exists()
    code = f"""
import numpy as np
from stable_baselines3 import DQN
from search_coverage_envs.search_coverage import SearchCoverageEnv
from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN
env = CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(40, 24), max_points=192, max_episode_steps=40),
                           on_illegal="raise")
obs, _ = env.reset(seed=7)
plain = DQN.load(r"{model_zip}", buffer_size=1)
assert plain.num_timesteps == 160, plain.num_timesteps
assert 0 <= int(plain.predict(obs, deterministic=True)[0]) < 6
ours = MaskedDQN.load(r"{model_zip}", buffer_size=1)
done, steps = False, 0
while not done:
    a, _ = ours.predict(obs, deterministic=True, action_masks=env.action_masks())
    obs, r, term, trunc, info = env.step(int(a))
    done, steps = term or trunc, steps + 1
print("ok", steps)
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-2:] == ["ok", "40"]


def test_shipped_cpu_sections_use_the_extractors_cpu_preset():
    """The YAML spells the preset out (the zoo evals strings); it must stay CPU_PRESET."""
    from sb3_pointcloud.extractor import CPU_PRESET

    checked = 0
    for algo in zoo.ZOO_ALGOS:
        for env_id, section in yaml.safe_load(open(zoo.config_path(algo))).items():
            if not env_id.startswith("SearchCoverage"):  # presets: the paper's and the ablations
                continue
            ex = zoo.config_kwargs(section, "policy_kwargs")["features_extractor_kwargs"]
            # The deliberate changes: Rainbow adds the raster branch (issue 23), and MultiRoom's
            # Rainbow has 64 centroids for the bigger map.
            expected = {**CPU_PRESET, "raster_size": 27} if algo == "rainbow" else CPU_PRESET
            if (algo, env_id) == ("rainbow", "SearchCoverage-MultiRoom-v0"):
                expected = {**expected, "arch": "Cs64h4"}
            assert ex == expected, (algo, env_id)
            checked += 1
    assert checked == 9


@pytest.mark.parametrize("masked", [True, False])
def test_enjoy_plays_the_masked_policy_unless_told_otherwise(masked):
    """The zoo's enjoy calls predict(obs) without masks; under patched_zoo(inference=True) our
    models take them from the env that enjoy made (rl_zoo3's create_test_env)."""
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    kw = {"sensor_resolution": (40, 24), "max_points": 192, "max_episode_steps": 20}
    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw)), seed=0)
    obs = env.reset()
    while env.env_method("action_masks")[0][0]:  # turn until "forward" is illegal
        obs, *_ = env.step(np.array([4]))
    with patched_zoo(inference=True, masked=masked) as play:
        from rl_zoo3 import enjoy, utils

        assert enjoy.create_test_env.__name__ == "make"  # the remembering wrapper
        play.env = env  # what the patched create_test_env records
        cls = utils.ALGOS["masked_dqn"]
        model = cls("PointCloudPolicy", env, buffer_size=10, learning_starts=0, seed=0, policy_kwargs=dict(
            net_arch=[16], features_extractor_kwargs=dict(arch="Cs16h2", k=8, embed_dim=8, block_dims=(16,),
                                                          attn_dim=16)))
        _always_forward(model)
        action, _ = model.predict(obs, deterministic=True)
    assert play.env is None  # forgotten on exit
    legal = env.env_method("action_masks")[0]
    assert legal[int(action[0])] == masked  # masked: a legal turn; unmasked: forward, into the wall


def test_the_eval_env_gets_the_configs_env_kwargs():
    """rl_zoo3 gives a config's env_kwargs to the training env only (unless --env-kwargs is
    given); under patched_zoo the evaluation env gets them too."""
    from rl_zoo3.exp_manager import ExperimentManager

    from search_coverage_envs.contract import ObsLayout

    conf = zoo.config_path("rainbow")
    with patched_zoo():
        manager = ExperimentManager(argparse.Namespace(), "rainbow", "SearchCoverage-v0", "logs", config=conf)
        hyperparams, _ = manager.read_hyperparameters()
        manager._preprocess_hyperparams(hyperparams)
        assert manager.eval_env_kwargs == manager.env_kwargs
        assert manager.env_kwargs["trail"] and manager.env_kwargs["time_horizon"] == 100
        env = manager.create_envs(1, eval_env=True, no_log=True)
    assert ObsLayout.from_shape(env.observation_space.shape) == ObsLayout(trail=True, time_feature=True)


def test_checkpoint_pair_survives_a_failed_buffer_write(tmp_path):
    """A full disk (here: the buffer write raising) must leave the previous model + buffer pair."""
    import pickle

    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, MaskedDQN
    from sb3_pointcloud.callbacks import ResumableCheckpoint
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(40, 24), max_points=192)))
    model = MaskedDQN("PointCloudPolicy", env, buffer_size=500, learning_starts=50, seed=0, policy_kwargs=dict(
        net_arch=[8], features_extractor_kwargs=dict(arch="Cs16h2", k=8, embed_dim=8, block_dims=(8,), attn_dim=8)))
    folder = tmp_path / "checkpoint"
    cb = ResumableCheckpoint(save_freq=40, save_path=str(folder))
    model.learn(90, callback=cb)  # checkpoints at the rollouts after 40 and 80 steps
    first_steps = MaskedDQN.load(folder / "model.zip", buffer_size=1).num_timesteps
    assert folder.is_symlink() and first_steps >= 80

    def full_disk(path):
        open(path, "wb").write(b"partial")
        raise OSError(28, "No space left on device")

    model.learn(40, reset_num_timesteps=False)  # on, past the checkpoint
    model.save_replay_buffer = full_disk
    with pytest.raises(OSError):
        cb.save()
    # The checkpoint is still the previous complete pair, model and buffer in step.
    assert MaskedDQN.load(folder / "model.zip", buffer_size=1).num_timesteps == first_steps
    with open(folder / "replay_buffer.pkl", "rb") as f:
        assert pickle.load(f).size() == first_steps


@pytest.mark.slow
def test_kill_resume_save_kill_resume_through_the_cli(tmp_path):
    """Twice over: a killed run resumes with -i, checkpoints again (the save that used to fail to
    pickle), is killed again, and resumes from its own checkpoint with the step count and buffer."""
    import pickle
    import signal
    import time

    from sb3_pointcloud import MaskedDQN

    ckpt = "[{'sb3_pointcloud.callbacks.ResumableCheckpoint': {'save_freq': 100}}]"
    base = ["train", "--algo", "masked_dqn", *TINY, "-f", "logs", "--eval-freq", "-1", *_small_params("masked_dqn"),
            f"callback:{ckpt}", "-n", "100000"]

    def run_until_checkpoint(extra, run_id, after_steps):
        proc = subprocess.Popen([sys.executable, "-m", "sb3_pointcloud", *base, *extra], cwd=tmp_path,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        folder = tmp_path / "logs" / "masked_dqn" / f"SearchCoverage-v0_{run_id}" / "checkpoint"
        deadline = time.time() + 300
        steps = 0
        while time.time() < deadline and proc.poll() is None:
            if (folder / "model.zip").exists():
                try:
                    steps = MaskedDQN.load(folder / "model.zip", buffer_size=1).num_timesteps
                except Exception:  # noqa: BLE001 - swapped under us; read again
                    steps = 0
                if steps >= after_steps:
                    break
            time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate()
        assert steps >= after_steps, err[-3000:]
        steps = MaskedDQN.load(folder / "model.zip", buffer_size=1).num_timesteps
        with open(folder / "replay_buffer.pkl", "rb") as f:
            size = pickle.load(f).size()
        assert size == steps, "model and buffer are one pair"
        return folder, steps

    folder1, steps1 = run_until_checkpoint(["--seed", "2"], 1, 100)
    folder2, steps2 = run_until_checkpoint(["-i", str(folder1 / "model.zip"), "--seed", "3"], 2, steps1 + 100)
    assert steps2 > steps1  # the resumed run counted on and saved (no PicklingError)
    folder3, steps3 = run_until_checkpoint(["-i", str(folder2 / "model.zip"), "--seed", "4"], 3, steps2 + 100)
    assert steps3 > steps2
