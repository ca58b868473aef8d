"""Bad inputs get a clear error that names the argument: a table, so none quietly reopens."""

import re
import subprocess
import sys

import numpy as np
import pytest

from sb3_pointcloud.algorithms.masked import validate_masks
from sb3_pointcloud.baselines import make_baseline

MASK_CASES = [
    (np.zeros(6, bool), "allows no action"),
    (np.zeros((2, 6), bool), "allows no action"),
    (np.array([1, 3, 4, 5, 0, 2]), "index list"),
    (np.array([np.nan, 1, 1, 1, 1, 1]), "0/1"),
    (np.ones(5, bool), r"shape \(6,\)"),
    (np.ones((2, 3), bool), "shape"),
    (np.ones((1, 1, 6), bool), "shape"),
    (np.array(["a"] * 6), "dtype"),
    (np.array([None] * 6), "dtype"),
]


@pytest.mark.parametrize("masks, message", MASK_CASES)
def test_bad_action_masks_are_refused(masks, message):
    with pytest.raises(ValueError, match=message):
        validate_masks(masks, 6)


def test_good_action_masks_pass_in_each_form():
    np.testing.assert_array_equal(validate_masks([1, 0, 1, 1, 1, 1], 6), [[True, False, True, True, True, True]])
    assert validate_masks(np.ones((3, 6)), 6, n_rows=3).dtype == bool
    with pytest.raises(ValueError, match=r"shape \(6,\) or \(2, 6\)"):
        validate_masks(np.ones((3, 6), bool), 6, n_rows=2)


@pytest.mark.parametrize("algo", ["MaskedDQN", "MaskedQRDQN", "Rainbow"])
def test_predict_refuses_masks_that_allow_nothing(algo):
    import sb3_pointcloud
    from envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(sensor_resolution=(40, 24), max_points=192)
    extra = {"n_quantiles": 5} if algo == "MaskedQRDQN" else ({"n_atoms": 11} if algo == "Rainbow" else {})
    model = getattr(sb3_pointcloud, algo)("PointCloudPolicy", env, buffer_size=10, policy_kwargs={
        "net_arch": [8], "features_extractor_kwargs": {"arch": "Cs16h2", "k": 8, "embed_dim": 8, "block_dims": (8,),
                                                       "attn_dim": 8}, **extra})
    obs, _ = env.reset(seed=0)
    for deterministic in (True, False):
        with pytest.raises(ValueError, match="action_masks row 0 allows no action"):
            model.predict(obs, deterministic=deterministic, action_masks=np.zeros(6, bool))
    with pytest.raises(ValueError, match="index list"):
        model.predict(obs, action_masks=[1, 3, 4, 5, 0, 2])


@pytest.mark.parametrize("name, message", [
    ("lookahead-12", r"in \[1, 4\]"), ("lookahead-0", r"in \[1, 4\]"), ("lookahead-x", "integer depth"),
    ("lookahead--1", r"in \[1, 4\]"), ("greedyy", "unknown baseline"),
])
def test_bad_baselines_are_refused_at_once(name, message):
    from envs.search_coverage import SearchCoverageEnv

    with pytest.raises(ValueError, match=message):
        make_baseline(name, SearchCoverageEnv(sensor_resolution=(8, 6)))


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "sb3_pointcloud", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.parametrize("args, message", [
    (["evaluate", "--agents", "greedy", "--out", "afile"], "--out 'afile' is a file"),
    (["record-episode", "--out", "afile"], "--out 'afile' is a file"),
    (["plot-training", "logs", "--out", "adir"], "--out 'adir' is a folder"),
    (["evaluate", "--agents", "greedy", "--episodes", "0"], "--episodes must be >= 1"),
    (["evaluate", "--agents", "greedy", "--epsilon", "2"], r"--epsilon must be in \[0, 1\]"),
    (["evaluate", "--agents", "lookahead-12", "--episodes", "1", "--steps", "1"], r"in \[1, 4\]"),
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-n", "-100"], "-n/--n-timesteps must be"),
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-n", "ten"], "-n/--n-timesteps must be"),
])
def test_bad_cli_arguments_fail_before_any_work(args, message, tmp_path):
    (tmp_path / "afile").write_text("keep me")
    (tmp_path / "adir").mkdir()
    out = _cli(*args, cwd=tmp_path)
    assert out.returncode != 0 and re.search(message, out.stderr), out.stderr[-2000:]
    assert (tmp_path / "afile").read_text() == "keep me"


ENV_CASES = [
    ({"sensor_height": 7.0}, "sensor_height=7.0 is above 6.5 cells"),
    ({"sensor_height": 10}, "sensor_height=10 is above"),
    ({"target_height": 6.6}, "target_height=6.6 is above"),
    ({"wall_height": 9.0}, "wall_height=9.0 is above"),
    ({"background_voxel": 1e-4}, "background_voxel=0.0001"),
    ({"target_voxel": 1e-3}, "target_voxel=0.001"),
    ({"sensor_resolution": (100000, 100000)}, "sensor_resolution"),
    ({"sensor_pitch": True}, "sensor_pitch"),
    ({"dropout": True}, "dropout"),
    ({"trail": True, "trail_decay": True}, "trail_decay"),
    ({"trail": 1}, "trail must be True or False"),
    ({"time_feature": "yes"}, "time_feature must be True or False"),
    ({"time_feature": True, "max_episode_steps": None}, "time_horizon"),
    ({"time_feature": True, "time_horizon": 0}, "time_horizon"),
    ({"trail": True, "trail_points": 0}, "trail_points"),
    ({"max_points": 100}, "max_points=100 is too small"),
    ({"n_targets": -1}, "n_targets"),
    ({"sensor_max_range": 0.2}, "sensor_max_range must exceed"),
    ({"collision_reward": float("nan")}, "collision_reward"),
    ({"render_mode": "human"}, "render_mode"),
]


@pytest.mark.parametrize("kwargs, message", ENV_CASES, ids=[str(k) for k, _ in ENV_CASES])
def test_bad_env_arguments_name_the_argument(kwargs, message):
    from envs.search_coverage import SearchCoverageEnv

    with pytest.raises(ValueError, match=re.escape(message)):
        SearchCoverageEnv(**{"sensor_resolution": (8, 6), **kwargs})


def test_observations_stay_inside_their_box_for_random_valid_configurations():
    from envs.search_coverage import SearchCoverageEnv

    rng = np.random.default_rng(0)
    for _ in range(12):
        kw = {"sensor_resolution": (24, 16), "sensor_height": float(rng.uniform(0.3, 6.5)),
              "sensor_pitch": float(rng.uniform(-60, 60)), "target_height": float(rng.uniform(0.5, 6.5)),
              "wall_height": float(rng.uniform(0.3, 6.5)), "trail": bool(rng.random() < 0.5),
              "time_feature": bool(rng.random() < 0.5), "time_horizon": 20, "max_points": 512,
              "scene": str(rng.choice(["one_room", "clutter"]))}
        env = SearchCoverageEnv(**kw)
        obs, _ = env.reset(seed=int(rng.integers(1000)))
        for _ in range(25):
            assert env.observation_space.contains(obs), kw
            obs, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
            if term or trunc:
                obs, _ = env.reset()
