"""The shipped agent (pretrained/, rl-trained-agents layout): plain SB3 load, a masked episode,
and the zoo's enjoy on it."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch as th

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
RUN = os.path.join(ROOT, "pretrained", "rainbow", "SearchCoverage-v0_1")
MODEL = os.path.join(RUN, "SearchCoverage-v0.zip")


def test_shipped_agent_is_laid_out_as_the_zoos_and_small():
    for path in (MODEL, os.path.join(RUN, "SearchCoverage-v0", "config.yml"),
                 os.path.join(RUN, "SearchCoverage-v0", "args.yml")):
        assert os.path.isfile(path), path
    assert os.path.getsize(MODEL) < 5e6


def test_shipped_agent_is_inference_only():
    """scripts/ship_pretrained.py drops Adam's moments (issue 23: strip the optimizer state)."""
    import io
    import zipfile

    with zipfile.ZipFile(MODEL) as z:
        state = th.load(io.BytesIO(z.read("policy.optimizer.pth")), weights_only=True)
    assert state["state"] == {} and state["param_groups"]


def test_stripping_the_optimizer_keeps_the_policy_and_sb3s_load(tmp_path):
    import importlib.util

    from stable_baselines3 import DQN

    from sb3_pointcloud import Rainbow
    from sb3_pointcloud.presets import TINY_ENV, TINY_EXTRACTOR
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    spec = importlib.util.spec_from_file_location("ship", os.path.join(ROOT, "scripts", "ship_pretrained.py"))
    ship = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship)
    env = SearchCoverageEnv(**TINY_ENV)
    model = Rainbow("PointCloudPolicy", env, buffer_size=200, learning_starts=20, batch_size=8, seed=0,
                    policy_kwargs={"features_extractor_kwargs": TINY_EXTRACTOR, "net_arch": [16], "n_atoms": 11})
    model.learn(40)  # Adam has moments now
    model.save(tmp_path / "full.zip")
    ship.strip_optimizer(str(tmp_path / "full.zip"), str(tmp_path / "lean.zip"))
    assert os.path.getsize(tmp_path / "lean.zip") < os.path.getsize(tmp_path / "full.zip")
    full, lean = Rainbow.load(tmp_path / "full.zip"), DQN.load(tmp_path / "lean.zip")  # exact-match load
    obs, _ = env.reset(seed=3)
    with th.no_grad():
        np.testing.assert_array_equal(full.q_net(th.as_tensor(obs)[None]).numpy(), lean.q_net(th.as_tensor(obs)[None]).numpy())
    assert lean.policy.optimizer.state_dict()["state"] == {}
    Rainbow.load(tmp_path / "lean.zip", env=env).learn(10)  # training can go on from it, Adam afresh


def test_plain_sb3_load_plays_a_masked_episode():
    import gymnasium as gym
    from stable_baselines3 import DQN

    import search_coverage_envs  # noqa: F401
    from sb3_pointcloud.model_files import model_env_options

    model = DQN.load(MODEL, buffer_size=1, device="cpu")  # the plain SB3 API; C51Policy comes from its path
    env = gym.make("SearchCoverage-v0", max_episode_steps=100, **model_env_options(MODEL, 100))
    assert env.observation_space.shape == model.observation_space.shape
    obs, info = env.reset(seed=12345)
    total, steps, done = 0.0, 0, False
    while not done:
        with th.no_grad():
            q = model.q_net(th.as_tensor(obs)[None])[0].numpy()  # expected Q per action
        a = int(np.argmax(np.where(info["action_mask"] > 0, q, -np.inf)))
        obs, r, term, trunc, info = env.step(a)
        total, steps, done = total + r, steps + 1, term or trunc
    assert not info["collided"] and steps == 100
    assert total > 150  # random legal averages about 250 at 100 steps; this guards a broken load


@pytest.mark.slow
def test_zoo_enjoy_runs_the_shipped_agent_masked(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sb3_pointcloud", "enjoy", "--algo", "rainbow", "--env",
                          "SearchCoverage-v0", "-f", os.path.abspath(os.path.join(ROOT, "pretrained")), "-n", "120",
                          "--no-render"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    lengths = [int(line.split()[-1]) for line in out.stdout.splitlines() if line.startswith("Episode Length")]
    assert lengths and all(n == 100 for n in lengths), out.stdout[-2000:]  # masked: no wall ends an episode


def test_record_episode_reads_the_models_memory_options(tmp_path):
    """record-episode builds the env the model was trained for (trail, time feature), as evaluate
    does; before, a memory model needed them repeated in --env-kwargs or failed on its shape."""
    from sb3_pointcloud.cli import main
    from sb3_pointcloud.model_files import model_env_options

    assert model_env_options(MODEL, 6) != {}  # the shipped agent has the memory channels
    out = tmp_path / "ep"
    assert main(["record-episode", "--agent", MODEL, "--steps", "6", "--out", str(out)]) == 0
    assert (out / "trajectory.png").stat().st_size > 0 and (out / "episode.gif").stat().st_size > 0


def test_rainbow_load_predicts_with_the_envs_masks():
    """The SB3-style call the README shows: ``Rainbow.load`` + ``predict(obs, action_masks=...)``."""
    import gymnasium as gym

    import search_coverage_envs  # noqa: F401
    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from sb3_pointcloud.model_files import model_env_options

    model = Rainbow.load(MODEL, device="cpu")
    env = CollisionFreeWrapper(gym.make("SearchCoverage-v0", max_episode_steps=100, **model_env_options(MODEL, 100)))
    obs, _ = env.reset(seed=4321)
    done, steps = False, 0
    while not done:
        action, _ = model.predict(obs, deterministic=True, action_masks=env.action_masks())
        obs, _, term, trunc, info = env.step(int(action))  # the wrapper refuses an illegal action
        done, steps = term or trunc, steps + 1
    assert steps == 100 and not info["collided"] and info["targets_found"] >= 1


def test_shipped_config_matches_the_shipped_model_and_names_no_machine_path():
    import yaml

    folder = os.path.join(RUN, "SearchCoverage-v0")
    for name in ("config.yml", "args.yml"):
        text = open(os.path.join(folder, name)).read()
        assert "/work/" not in text and "/home/" not in text and "/root/" not in text, name
    config = dict(yaml.load(open(os.path.join(folder, "config.yml")), Loader=yaml.UnsafeLoader))
    args = dict(yaml.load(open(os.path.join(folder, "args.yml")), Loader=yaml.UnsafeLoader))
    assert config["n_timesteps"] == args["n_timesteps"] == 50000  # the model trained 50k steps
    average = next(c for c in config["callback"] if "sb3_pointcloud.callbacks.WeightAverage" in c)
    assert average["sb3_pointcloud.callbacks.WeightAverage"]["deploy"] == 0.998  # the zip is that average
