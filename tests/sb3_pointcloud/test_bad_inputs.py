"""Bad inputs get a clear error that names the argument: a table, so none quietly reopens."""

import os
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
    from search_coverage_envs.search_coverage import SearchCoverageEnv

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
    from search_coverage_envs.search_coverage import SearchCoverageEnv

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
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-n", "ten"], "-n/--n-timesteps: invalid int value: 'ten'"),
    # One parse of argv, the zoo's parser and ours, without prefixes: every form argparse accepts.
    (["train", "--env", "SearchCoverage-v0", "--n-timestep", "0"], "unrecognized arguments: --n-timestep 0"),
    (["train", "--env", "SearchCoverage-v0", "--n-time=0"], "unrecognized arguments: --n-time=0"),
    (["train", "--env", "SearchCoverage-v0", "--n-timesteps", "-1"], "-n/--n-timesteps must be >= 1, got -1"),
    (["train", "--env", "SearchCoverage-v0", "--conf-file=missing.yml"], "--conf-file 'missing.yml': no such file"),
    (["train", "--env", "SearchCoverage-v0", "-conf", "missing.yml"], "--conf-file 'missing.yml': no such file"),
    (["train", "--algo=masked_dqn", "--env", "SearchCoverage-v0", "--preset", "nosuch"],
     "no preset 'nosuch' for 'SearchCoverage-v0' in .*masked_dqn.yml"),
    (["train", "--algo=nosuch", "--env", "SearchCoverage-v0"], "argument --algo: invalid choice: 'nosuch'"),
    (["train", "--env", "SearchCoverage-v0", "--preset", "plain-td", "--conf-file", "x.yml"],
     "--preset / --arch apply to our shipped configs"),
    (["train", "--env", "SearchCoverage-v0", "--num-threads", "0"], "--num-threads must be >= 1"),
    (["train", "--env", "SearchCoverage-v0", "--eval-episodes", "0"], "--eval-episodes must be >= 1, got 0"),
    (["train", "--env", "SearchCoverage-v0", "--seed", "-5"], "--seed must be >= -1, got -5"),
    (["train", "--env", "SearchCoverage-v0", "--track"], "--track \\(Weights & Biases\\) is not supported"),
    (["train", "--env", "SearchCoverage-v0", "-i", "model.txt"], "-i 'model.txt': no such model file"),
    # argparse keeps the last -n, and reads --flag=value: each one is checked
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-n", "10", "-n", "0"], "-n/--n-timesteps must be"),
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "--n-timesteps=0"], "-n/--n-timesteps must be"),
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

ENV_CASES_2 = [
    ({"sensor_resolution": (0, 6)}, "sensor_resolution must be two positive integers, got (0, 6)"),
    ({"sensor_resolution": (8,)}, "sensor_resolution must be a pair (width, height), got (8,)"),
    ({"sensor_resolution": "abc"}, "sensor_resolution must be a pair (width, height), got 'abc'"),
    ({"sensor_resolution": (8.5, 6)}, "sensor_resolution must be two positive integers"),
    ({"sensor_fov": (0, 43)}, "sensor_fov (horizontal) must lie in (0, 180) degrees"),
    ({"sensor_fov": (58, 190)}, "sensor_fov (vertical) must lie in (0, 180) degrees"),
    ({"sensor_fov": 58}, "sensor_fov must be a pair, got 58"),
    ({"n_targets": 1.5}, "n_targets must be an integer >= 0, got 1.5"),
    ({"n_targets": True}, "n_targets must be an integer >= 0, got True"),
    ({"n_targets": 500}, "does not fit scene 'one_room'"),
    ({"n_obstacles": -1}, "n_obstacles must be an integer >= 0, got -1"),
    ({"n_obstacles": 2.5}, "n_obstacles must be an integer >= 0, got 2.5"),
    ({"n_obstacles": 10000}, "does not fit scene 'one_room'"),
    ({"max_episode_steps": 0}, "max_episode_steps must be an integer >= 1, got 0"),
    ({"max_episode_steps": -1}, "max_episode_steps must be an integer >= 1, got -1"),
    ({"max_episode_steps": 2.5}, "max_episode_steps must be an integer >= 1, got 2.5"),
    ({"depth_noise": -0.1}, "depth_noise must be a non-negative finite number, got -0.1"),
    ({"depth_noise": float("nan")}, "depth_noise must be a non-negative finite number, got nan"),
    ({"depth_noise": "0.1"}, "depth_noise must be a non-negative finite number, got '0.1'"),
    ({"dropout": 1.0}, "dropout must lie in [0, 1), got 1.0"),
    ({"dropout": -0.1}, "dropout must lie in [0, 1), got -0.1"),
    ({"dropout": float("nan")}, "dropout must lie in [0, 1), got nan"),
    ({"trail": True, "trail_decay": 0.0}, "trail_decay must lie in (0, 1], got 0.0"),
    ({"trail": True, "trail_decay": 1.5}, "trail_decay must lie in (0, 1], got 1.5"),
    ({"trail": True, "trail_points": -1}, "trail_points must be an integer >= 1, got -1"),
    ({"trail": True, "trail_points": 2.5}, "trail_points must be an integer >= 1, got 2.5"),
    ({"time_feature": True, "time_horizon": -5}, "time_horizon must be an integer >= 1, got -5"),
    ({"time_feature": True, "time_horizon": 2.5}, "time_horizon must be an integer >= 1, got 2.5"),
    ({"collision_reward": float("inf")}, "collision_reward must be a finite number, got inf"),
    ({"collision_reward": "a"}, "collision_reward must be a finite number, got 'a'"),
    ({"scene": "nosuch"}, "scene must be one of ('one_room', 'multi_room', 'clutter'), got 'nosuch'"),
    ({"scene": 3}, "scene must be one of"),
    ({"sensor_height": -1.0}, "sensor_height must be a positive finite number, got -1.0"),
    ({"sensor_height": 0.0}, "sensor_height must be a positive finite number, got 0.0"),
    ({"sensor_height": float("nan")}, "sensor_height must be a positive finite number, got nan"),
    ({"target_height": 0.0}, "target_height must be a positive finite number, got 0.0"),
    ({"wall_height": -1.0}, "wall_height must be a positive finite number, got -1.0"),
    ({"max_points": 0}, "max_points must be an integer >= 1, got 0"),
    ({"max_points": 1000.5}, "max_points must be an integer >= 1, got 1000.5"),
    ({"max_points": True}, "max_points must be an integer >= 1, got True"),
    ({"sensor_min_range": -1.0}, "sensor_min_range must be a positive finite number, got -1.0"),
    ({"sensor_min_range": 5.0, "sensor_max_range": 4.0}, "sensor_max_range must exceed sensor_min_range, got 4.0 <= 5.0"),
    ({"sensor_max_range": float("inf")}, "sensor_max_range must be a positive finite number, got inf"),
    ({"sensor_pitch": 95.0}, "sensor_pitch must lie in (-90, 90) degrees, got 95.0"),
    ({"sensor_pitch": float("nan")}, "sensor_pitch must lie in (-90, 90) degrees, got nan"),
    ({"background_voxel": 0.0}, "background_voxel must be a positive finite number, got 0.0"),
    ({"target_voxel": -0.1}, "target_voxel must be a positive finite number, got -0.1"),
    ({"background_voxel": "x"}, "background_voxel must be a positive finite number, got 'x'"),
    ({"render_mode": "rgb"}, "render_mode must be None or one of ['rgb_array'], got 'rgb'"),
    ({"render_mode": 1}, "render_mode must be None or one of ['rgb_array'], got 1"),
]
ENV_CASES += ENV_CASES_2  # every constructor argument, checked by test_bad_env_arguments_name_the_argument


@pytest.mark.parametrize("kwargs, message", ENV_CASES, ids=[str(k) for k, _ in ENV_CASES])
def test_bad_env_arguments_name_the_argument(kwargs, message):
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    with pytest.raises(ValueError, match=re.escape(message)):
        SearchCoverageEnv(**{"sensor_resolution": (8, 6), **kwargs})


def test_observations_stay_inside_their_box_for_random_valid_configurations():
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    rng = np.random.default_rng(0)
    for _ in range(16):
        kw = {"sensor_resolution": (24, 16), "sensor_height": float(rng.uniform(0.3, 6.5)),
              "sensor_pitch": float(rng.uniform(-20, 60)), "target_height": float(rng.uniform(0.5, 6.5)),
              "wall_height": float(rng.uniform(0.3, 6.5)), "trail": bool(rng.random() < 0.5),
              "time_feature": bool(rng.random() < 0.5), "time_horizon": 20, "max_points": 512,
              "scene": str(rng.choice(["one_room", "clutter"])),
              "depth_noise": float(rng.choice([0.0, 0.05, 0.3])), "dropout": float(rng.choice([0.0, 0.2]))}
        env = SearchCoverageEnv(**kw)
        obs, _ = env.reset(seed=int(rng.integers(1000)))
        for _ in range(25):  # with depth noise too (a noisy ray can land past a wall)
            assert env.observation_space.contains(obs), kw
            obs, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
            if term or trunc:
                obs, _ = env.reset()


RESET_CASES = [
    ({"targets": 5}, "options['targets'] must be a list of (x, y) cells"),
    ({"targets": [5, 5, 6]}, "options['targets'] must be a list of (x, y) cells"),
    ({"targets": "ab"}, "options['targets'] must be a list of (x, y) cells"),
    ({"targets": [(3.5, 3)]}, "options['targets'] must be integer cells"),
    ({"targets": [(0, 0)]}, "options['targets'] must be free cells"),
    ({"targets": [(3, 3), (4, 4), (5, 5)]}, "more than n_targets=2"),
    ({"targets": [(1, 2), (2, 1)], "pose": (1, 1, 0)}, "cut the free cells apart"),
    ({"targets": [(3, 3), (3, 3)]}, "distinct cells"),
    ({"pose": (5.9, 5.9, 1.7)}, "options['pose'] must be three integers"),
    ({"pose": "abc"}, "options['pose'] must be three integers"),
    ({"pose": (1, 1)}, "options['pose'] must be three integers"),
    ({"pose": (True, 1, 0)}, "options['pose'] must be three integers"),
    ({"pose": (1, 1, 7)}, "a heading in 0..3"),
    ({"pose": (0, 0, 0)}, "a free cell"),
    ({"target": [(3, 3)]}, "reset options must be among"),
]

RESET_CASES_2 = [
    (5, "reset options must be a dict with keys among ['obstacles', 'pose', 'targets'], got 5"),
    ([("pose", (1, 1, 0))], "reset options must be a dict"),
    ({"pose": (1, 1, -1)}, "options['pose'] must be a free cell and a heading in 0..3"),
    ({"pose": (100, 1, 0)}, "options['pose'] must be a free cell and a heading in 0..3"),
    ({"targets": [(100, 1)]}, "options['targets'] must be free cells inside the 13x13 grid"),
    ({"targets": [(-1, 1)]}, "options['targets'] must be free cells inside the 13x13 grid"),
]
RESET_CASES += RESET_CASES_2  # options of any type, checked by test_bad_reset_options_name_the_option


@pytest.mark.parametrize("options, message", RESET_CASES, ids=[str(o) for o, _ in RESET_CASES])
def test_bad_reset_options_name_the_option(options, message):
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(sensor_resolution=(8, 6))
    with pytest.raises(ValueError, match=re.escape(message)):
        env.reset(seed=0, options=options)


EXTRACTOR_CASES = [
    ({"arch": "Cs32h3", "attn_dim": 64}, "divisible by the heads"),
    ({"attn_dim": 0}, "attn_dim must be a positive integer"),
    ({"embed_dim": -1}, "embed_dim must be a positive integer"),
    ({"block_dims": (0,)}, "block_dims[0] must be a positive integer"),
    ({"k": 0}, "k must be >= 1"),
    ({"arch": "Xs32h4"}, "the first letter must be C or S"),
    ({"block_dims": ()}, "needs one width per block"),
    ({"space": "float64"}, "must be float32"),
    ({"space": "2 channels"}, "at least 4 channels"),
    ({"space": "dict"}, "observation_space must be a Box"),
]

EXTRACTOR_CASES_2 = [
    ({"k": 2.5}, "k must be >= 1 (a whole number), got 2.5"),
    ({"k": True}, "k must be >= 1 (a whole number), got True"),
    ({"k": -1}, "k must be >= 1 (a whole number), got -1"),
    ({"arch": "Cs32h0"}, "needs h<heads> with heads >= 1"),
    ({"arch": ""}, "arch must be a string"),
    ({"arch": "C"}, "needs at least one s<samples>"),
    ({"arch": 5}, "arch must be a string"),
    ({"embed_dim": True}, "embed_dim must be a positive integer, got True"),
    ({"attn_dim": 2.5}, "attn_dim must be a positive integer, got 2.5"),
    ({"egocentric": "yes"}, "egocentric must be True or False, got 'yes'"),
    ({"fps_ordered": 1}, "fps_ordered must be True or False, got 1"),
    ({"bf16": None}, "bf16 must be True or False, got None"),
    ({"block_dims": 64}, "block_dims must be a tuple of widths, one per block, got 64"),
    ({"n_attn_layers": -1}, "n_attn_layers must be a positive integer, got -1"),
    ({"space": "1-D"}, "observation_space must be a Box (N, C)"),
    ({"space": "discrete"}, "observation_space must be a Box (N, C), got Discrete(3)"),
]
EXTRACTOR_CASES += EXTRACTOR_CASES_2  # every argument, checked by test_bad_extractor_settings_are_refused_at_construction


@pytest.mark.parametrize("kwargs, message", EXTRACTOR_CASES, ids=[str(k) for k, _ in EXTRACTOR_CASES])
def test_bad_extractor_settings_are_refused_at_construction(kwargs, message):
    from gymnasium import spaces

    from sb3_pointcloud import PointCloudExtractor

    kwargs = dict(kwargs)
    space = {"float64": spaces.Box(-1, 1, (513, 11), np.float64), "2 channels": spaces.Box(-1, 1, (513, 2), np.float32),
             "dict": spaces.Dict({"a": spaces.Box(-1, 1, (513, 11), np.float32)}),
             "1-D": spaces.Box(-1, 1, (513,), np.float32), "discrete": spaces.Discrete(3)}.get(
        kwargs.pop("space", None), spaces.Box(-1, 1, (513, 11), np.float32))
    settings = {"arch": "Cs32h4", "k": 20, "embed_dim": 32, "block_dims": (64,), "attn_dim": 64, **kwargs}
    with pytest.raises(ValueError, match=re.escape(message)):
        PointCloudExtractor(space, **settings)


@pytest.mark.parametrize("loader", ["MaskedDQN", "Rainbow"])
def test_a_model_loaded_with_another_algorithms_class_is_refused(loader, tmp_path):
    import sb3_pointcloud
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(sensor_resolution=(8, 6), max_points=192)
    ex = {"arch": "Cs16h2", "k": 8, "embed_dim": 8, "block_dims": (8,), "attn_dim": 8}
    sb3_pointcloud.MaskedQRDQN("PointCloudPolicy", env, buffer_size=10, policy_kwargs={
        "n_quantiles": 5, "net_arch": [8], "features_extractor_kwargs": ex}).save(tmp_path / "qr.zip")
    sb3_pointcloud.Rainbow("PointCloudPolicy", env, buffer_size=10, policy_kwargs={
        "n_atoms": 5, "net_arch": [8], "features_extractor_kwargs": ex}).save(tmp_path / "c51.zip")
    with pytest.raises(ValueError, match=f"{loader} cannot train a DuelingQRDQNPolicy"):
        getattr(sb3_pointcloud, loader).load(tmp_path / "qr.zip", buffer_size=1)
    if loader == "MaskedDQN":  # a C51 zip would otherwise train under the DQN loss without a word
        with pytest.raises(ValueError, match="MaskedDQN cannot train a C51Policy"):
            sb3_pointcloud.MaskedDQN.load(tmp_path / "c51.zip", buffer_size=1)


def test_a_masked_algorithm_on_an_env_without_masks_says_so():
    import gymnasium as gym

    from sb3_pointcloud import MaskedDQN
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    class NoMasks(gym.Wrapper):  # hides the env's action_masks() from SB3's env_method
        def get_wrapper_attr(self, name):
            if name == "action_masks":
                raise AttributeError(name)
            return super().get_wrapper_attr(name)

    env = SearchCoverageEnv(sensor_resolution=(8, 6), max_points=192)
    model = MaskedDQN("PointCloudPolicy", NoMasks(env), buffer_size=50, learning_starts=10, policy_kwargs={
        "net_arch": [8], "features_extractor_kwargs": {"arch": "Cs16h2", "k": 8, "embed_dim": 8, "block_dims": (8,),
                                                       "attn_dim": 8}})
    with pytest.raises(TypeError, match="needs an env with action_masks"):
        model.learn(5)


@pytest.mark.parametrize("args, message", [
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-params", "gamma:0.9)"], "-params gamma"),
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-params", "gamma"], "expects key:value"),
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "--env-kwargs", "trail:(("], "--env-kwargs trail"),
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-i", "missing.zip"], "no such model file"),
])
def test_bad_zoo_arguments_fail_with_their_name(args, message, tmp_path):
    out = _cli(*args, cwd=tmp_path)
    assert out.returncode != 0 and message in out.stderr, out.stderr[-2000:]


@pytest.mark.parametrize("kwargs, message", [
    ({"sensor_min_range": 30.0, "sensor_max_range": 40.0}, "beyond the scene's diagonal"),
    ({"sensor_pitch": -30.0, "sensor_height": 4.0}, "every ray level or up"),
    ({"sensor_fov": (True, 43.0)}, "sensor_fov"),
])
def test_sensors_that_can_never_see_a_point_are_refused(kwargs, message):
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    with pytest.raises(ValueError, match=message):
        SearchCoverageEnv(**{"sensor_resolution": (8, 6), **kwargs})


@pytest.mark.parametrize("algo", ["MaskedDQN", "MaskedQRDQN", "Rainbow"])
def test_masked_predict_casts_observations_as_sb3_does_and_refuses_nan(algo):
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_pointcloud
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = make_vec_env(lambda: sb3_pointcloud.CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(40, 24),
                                                                                        max_points=192)))
    model = getattr(sb3_pointcloud, algo)("PointCloudPolicy", env, buffer_size=10, policy_kwargs={
        "features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}, "net_arch": [8]})
    obs, masks = env.reset(), np.stack(env.env_method("action_masks"))
    expected, _ = model.predict(obs, deterministic=True, action_masks=masks)
    for dtype in (np.float64, np.float16):
        got, _ = model.predict(obs.astype(dtype), deterministic=True, action_masks=masks)
        assert got == expected or dtype == np.float16  # float16 rounds the input, the call must still work
        single, _ = model.predict(obs[0].astype(dtype), deterministic=True, action_masks=masks[0])
        assert np.ndim(single) == 0
    bad = obs.copy()
    bad[0, 3, 0] = np.nan
    with pytest.raises(ValueError, match="observation contains NaN"):
        model.predict(bad, action_masks=masks)
    with pytest.raises(ValueError, match="[Oo]bservation"):
        model.predict(obs[:, :5], action_masks=masks)


def _tiny_model(algo="Rainbow", n_envs=1, **kw):
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_pointcloud
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env_kw = {"sensor_resolution": (40, 24), "max_points": 192, **kw.pop("env_kw", {})}
    env = make_vec_env(lambda: sb3_pointcloud.CollisionFreeWrapper(SearchCoverageEnv(**env_kw)), n_envs=n_envs)
    kw.setdefault("buffer_size", 50)
    return getattr(sb3_pointcloud, algo)("PointCloudPolicy", env, policy_kwargs={
        "features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}, "net_arch": [8]}, **kw)


@pytest.mark.parametrize("other, message", [
    ({"env_kw": {"trail": True, "trail_points": 8}}, "its observations have shape"),
    ({"n_envs": 2}, "it holds 2 envs, the model runs 1"),
    ({"algo": "MaskedDQN", "prioritized": True}, "it is prioritized, the model's buffer is not"),
])
def test_a_replay_buffer_that_does_not_fit_is_refused_at_load(tmp_path, other, message):
    source = _tiny_model(**{"algo": "MaskedDQN", **other})
    source.save_replay_buffer(tmp_path / "rb.pkl")
    model = _tiny_model("MaskedDQN")
    own = model.replay_buffer
    with pytest.raises(ValueError, match=message):
        model.load_replay_buffer(tmp_path / "rb.pkl")
    assert model.replay_buffer is own
    fitting = _tiny_model("MaskedDQN")
    fitting.save_replay_buffer(tmp_path / "ok.pkl")
    model.load_replay_buffer(tmp_path / "ok.pkl")  # the same settings load


HYPER_CASES = [
    ({"buffer_size": 0}, "buffer_size must be >= 1, got 0"),
    ({"buffer_size": -5}, "buffer_size must be >= 1"),
    ({"gamma": 1.5}, r"gamma must be <= 1.0, got 1.5"),
    ({"gamma": float("nan")}, "gamma must be a finite number"),
    ({"learning_rate": 0.0}, "learning_rate must be > 0.0"),
    ({"learning_rate": float("inf")}, "learning_rate must be a finite number"),
    ({"prioritized": "no"}, "prioritized must be True or False, got 'no'"),
    ({"masked_targets": None}, "masked_targets must be True or False, got None"),
    ({"double_q": 1}, "double_q must be True or False"),
    ({"batch_size": 0}, "batch_size must be >= 1, got 0"),
    ({"n_steps": 0}, "n_steps must be >= 1"),
    ({"n_steps": 2.5}, "n_steps must be a whole number"),
    ({"target_update_interval": 0}, "target_update_interval must be >= 1"),
    ({"exploration_final_eps": -0.1}, "exploration_final_eps must be >= 0.0"),
    ({"learning_starts": -1}, "learning_starts must be >= 0"),
    ({"train_freq": 0}, "train_freq must be >= 1"),
    ({"gradient_steps": 0}, "gradient_steps must be >= 1"),
    ({"max_grad_norm": 0.0}, "max_grad_norm must be > 0.0"),
    ({"replay_buffer_kwargs": {"side_store_size": 0}}, "side_store_size must be >= 1, got 0"),
    ({"replay_buffer_kwargs": {"alpha": -1.0}}, "alpha must be >= 0.0"),
    ({"replay_buffer_kwargs": {"beta": 2.0}}, "beta must be <= 1.0"),
    ({"replay_buffer_kwargs": {"handle_timeout_termination": "false"}}, "handle_timeout_termination must be True or False"),
    ({"policy_kwargs": {"v_max": float("inf"), "features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}}}, "v_max must be a finite"),
    ({"policy_kwargs": {"n_atoms": 1.5, "features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}}}, "n_atoms must be a whole"),
]


@pytest.mark.parametrize("kw, message", HYPER_CASES, ids=[str(k) for k, _ in HYPER_CASES])
def test_bad_hyperparameters_are_refused_with_their_name(kw, message):
    with pytest.raises(ValueError, match=message):
        if "policy_kwargs" in kw:
            from stable_baselines3.common.env_util import make_vec_env

            import sb3_pointcloud
            from search_coverage_envs.search_coverage import SearchCoverageEnv

            env = make_vec_env(lambda: sb3_pointcloud.CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(40, 24),
                                                                                                max_points=192)))
            sb3_pointcloud.Rainbow("PointCloudPolicy", env, buffer_size=50, **kw)
        else:
            _tiny_model(**kw)


def test_a_checkpoint_save_removes_the_tmp_folders_a_killed_save_left(tmp_path):
    from sb3_pointcloud.callbacks import ResumableCheckpoint

    model = _tiny_model("MaskedDQN")
    cb = ResumableCheckpoint(save_freq=10, save_path=str(tmp_path / "checkpoint"))
    cb.init_callback(model)
    stale = tmp_path / "checkpoint-40-123.tmp"
    stale.mkdir()
    (stale / "model.zip").write_bytes(b"half a zip")
    path = cb.save()
    assert not stale.exists() and os.path.isfile(path)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")) == []


@pytest.mark.parametrize("args, message", [
    (["evaluate", "--agents", "greedy", "--episodes", "1", "--steps", "1", "--env-kwargs", "max_points:5"],
     "max_points"),
    (["record-episode", "--agent", "greedy", "--steps", "2", "--env-kwargs", "sensor_fov:(0,0)"], "sensor_fov"),
])
def test_the_cli_prints_one_line_not_a_traceback(args, message, tmp_path):
    out = _cli(*args, cwd=tmp_path)
    assert out.returncode != 0 and message in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr and "error:" in out.stderr
    assert "Traceback" in _cli(*args, "--debug", cwd=tmp_path).stderr


# ---------------------------------------------------------------------------------------------
# Round two of the table (issue 25): every constructor argument, the step, the files a user hands
# us, the reports and the CLI. Each case expects a clear error that names the argument, or, where
# marked, the outcome that is right.




def test_an_env_without_targets_is_a_valid_pure_exploration_env():
    """Right outcome, not an error: n_targets=0 builds; the reward is then floor coverage alone."""
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(sensor_resolution=(8, 6), n_targets=0)
    _, first = env.reset(seed=0)
    total = 0.0
    for _ in range(5):
        _, reward, _, _, info = env.step(int(np.flatnonzero(env.action_masks())[0]))
        total += reward
    assert info["targets_found"] == 0 and total == info["floor_found"] - first["floor_found"] > 0


ACTION_MSG = "action must be an integer in [0, 6) (forward, backward, left, right, rotate_cw, rotate_ccw)"
BAD_ACTIONS = [7, -1, 2.5, "a", None, np.array([1, 2]), True]


@pytest.mark.parametrize("method", ["step", "peek"])
@pytest.mark.parametrize("action", BAD_ACTIONS, ids=[repr(a) for a in BAD_ACTIONS])
def test_bad_actions_are_refused_by_step_and_peek(method, action):
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = SearchCoverageEnv(sensor_resolution=(8, 6))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(ACTION_MSG)):
        getattr(env, method)(action)


def test_step_before_reset_says_to_call_reset():
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        SearchCoverageEnv(sensor_resolution=(8, 6)).step(0)








POLICY_CASES = [
    ("Rainbow", {"n_atoms": 1}, "n_atoms must be >= 2, got 1"),
    ("Rainbow", {"v_min": 10.0, "v_max": 5.0}, "v_max must exceed v_min, got v_min=10.0, v_max=5.0"),
    ("Rainbow", {"v_min": float("nan")}, "v_min must be a finite number, got nan"),
    ("Rainbow", {"spectral_norm": "yes"}, "spectral_norm must be True or False, got 'yes'"),
    ("Rainbow", {"dueling": 1}, "dueling must be True or False, got 1"),
    ("Rainbow", {"aux_gain": "yes"}, "aux_gain must be True or False, got 'yes'"),
    ("Rainbow", {"net_arch": [-1]}, "net_arch must be a list of layer widths (whole numbers >= 1), got [-1]"),
    ("Rainbow", {"net_arch": "256"}, "net_arch must be a list of layer widths (whole numbers >= 1), got '256'"),
    ("Rainbow", {"net_arch": [2.5]}, "net_arch must be a list of layer widths (whole numbers >= 1), got [2.5]"),
    ("MaskedQRDQN", {"n_quantiles": 0}, "n_quantiles must be >= 1, got 0"),
    ("MaskedQRDQN", {"n_quantiles": 2.5}, "n_quantiles must be a whole number, got 2.5"),
    ("MaskedQRDQN", {"dueling": "no"}, "dueling must be True or False, got 'no'"),
    ("MaskedQRDQN", {"net_arch": [0]}, "net_arch must be a list of layer widths"),
    ("MaskedDQN", {"spectral_norm": None}, "spectral_norm must be True or False, got None"),
    ("MaskedDQN", {"dueling": 0}, "dueling must be True or False, got 0"),
    ("MaskedDQN", {"net_arch": [True]}, "net_arch must be a list of layer widths"),
]


@pytest.mark.parametrize("algo, policy_kwargs, message", POLICY_CASES, ids=[f"{a}-{k}" for a, k, _ in POLICY_CASES])
def test_every_policy_argument_is_checked_before_torch_sees_it(algo, policy_kwargs, message):
    from stable_baselines3.common.env_util import make_vec_env

    import sb3_pointcloud
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    env = make_vec_env(lambda: sb3_pointcloud.CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(40, 24),
                                                                                        max_points=192)))
    with pytest.raises(ValueError, match=re.escape(message)):
        getattr(sb3_pointcloud, algo)("PointCloudPolicy", env, buffer_size=50, policy_kwargs={
            "features_extractor_kwargs": {"arch": "Cs8h1", "k": 4}, "net_arch": [8], **policy_kwargs})


HYPER_CASES_2 = [
    ("Rainbow", {"exploration_fraction": 1.5}, "exploration_fraction must be <= 1.0, got 1.5"),
    ("Rainbow", {"exploration_fraction": -0.1}, "exploration_fraction must be >= 0.0, got -0.1"),
    ("Rainbow", {"exploration_initial_eps": 2.0}, "exploration_initial_eps must be <= 1.0, got 2.0"),
    ("Rainbow", {"exploration_final_eps": 1.5}, "exploration_final_eps must be <= 1.0, got 1.5"),
    ("Rainbow", {"target_update_interval": 2.5}, "target_update_interval must be a whole number, got 2.5"),
    ("Rainbow", {"gamma": -0.1}, "gamma must be >= 0.0, got -0.1"),
    ("Rainbow", {"train_freq": (4, "epoch")}, "must be either 'step' or 'episode'"),
    ("Rainbow", {"train_freq": -1}, "train_freq must be >= 1, got -1"),
    ("Rainbow", {"tau": 1.5}, "tau must be <= 1.0, got 1.5"),
    ("Rainbow", {"tau": 0.0}, "tau must be > 0.0, got 0.0"),
    ("Rainbow", {"batch_size": 2.5}, "batch_size must be a whole number, got 2.5"),
    ("Rainbow", {"learning_starts": 1.5}, "learning_starts must be a whole number, got 1.5"),
    ("Rainbow", {"learning_rate": -1e-3}, "learning_rate must be > 0.0, got -0.001"),
    ("Rainbow", {"learning_rate": "fast"}, "learning_rate must be a finite number, got 'fast'"),
    ("Rainbow", {"max_grad_norm": float("nan")}, "max_grad_norm must be a finite number, got nan"),
    ("Rainbow", {"n_steps": True}, "n_steps must be a whole number, got True"),
    ("Rainbow", {"seed": "a"}, "seed must be a whole number, got 'a'"),
    ("Rainbow", {"seed": -3}, "seed must be >= 0, got -3"),
    ("Rainbow", {"verbose": "loud"}, "verbose must be a whole number, got 'loud'"),
    ("Rainbow", {"verbose": 5}, "verbose must be <= 2, got 5"),
    ("Rainbow", {"aux_gain_coef": 1.0, "aux_gain_labels": None}, "aux_gain_labels must be one of 'peek', 'reward', got None"),
    ("Rainbow", {"aux_gain_coef": 1.0, "aux_gain_labels": "seen2"}, "aux_gain_labels must be one of 'peek', 'reward', got 'seen2'"),
    ("Rainbow", {"aux_gain_coef": float("inf")}, "aux_gain_coef must be a finite number, got inf"),
    ("Rainbow", {"aux_gain_coef": -1}, "aux_gain_coef must be >= 0.0, got -1"),
    ("Rainbow", {"aux_gain_coef": True}, "aux_gain_coef must be a finite number, got True"),
    ("Rainbow", {"replay_buffer_kwargs": {"side_fraction": 1.5}}, "side_fraction must be None or lie in [0, 1], got 1.5"),
    ("Rainbow", {"replay_buffer_kwargs": {"side_fraction": -0.1}}, "side_fraction must be None or lie in [0, 1], got -0.1"),
    ("Rainbow", {"replay_buffer_kwargs": {"beta_final": 2.0}}, "beta_final must be <= 1.0, got 2.0"),
    ("Rainbow", {"replay_buffer_kwargs": {"alpha": float("nan")}}, "alpha must be a finite number, got nan"),
    ("Rainbow", {"replay_buffer_kwargs": {"gain_labels": "x"}}, "gain_labels must be one of (None, 'reward', 'peek'), got 'x'"),
    ("MaskedQRDQN", {"masked_targets": "yes"}, "masked_targets must be True or False, got 'yes'"),
    ("MaskedQRDQN", {"gamma": float("inf")}, "gamma must be a finite number, got inf"),
    ("MaskedDQN", {"double_q": "no"}, "double_q must be True or False, got 'no'"),
    ("MaskedDQN", {"buffer_size": 1.5}, "buffer_size must be a whole number, got 1.5"),
]


@pytest.mark.parametrize("algo, kw, message", HYPER_CASES_2, ids=[f"{a}-{k}" for a, k, _ in HYPER_CASES_2])
def test_every_algorithm_argument_is_checked_at_construction(algo, kw, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        _tiny_model(algo, **kw)


def test_an_unknown_buffer_argument_is_named():
    with pytest.raises(TypeError, match="unexpected keyword argument 'nosuch'"):
        _tiny_model("Rainbow", replay_buffer_kwargs={"nosuch": 1})


def test_gradient_steps_minus_one_keeps_sb3s_meaning():
    """Right outcome, not an error: -1 is SB3's 'as many gradient steps as env steps'."""
    assert _tiny_model("MaskedDQN", gradient_steps=-1).gradient_steps == -1


def _cartpole():
    import gymnasium as gym

    return gym.make("CartPole-v1")


WRAPPER_CASES = [
    ("on_illegal", "on_illegal must be 'raise' or 'collide', got 'x'"),
    ("no masks", "CollisionFreeWrapper needs an env with action_masks()"),
    ("epsilon -0.1", r"epsilon must be in [0, 1], got -0.1"),
    ("epsilon nan", r"epsilon must be in [0, 1], got nan"),
    ("loop breaker", "LoopBreaker needs an agent whose predict takes action_masks, got object"),
    ("gain-first", "the gain-first rule needs a model with a gain head"),
]


@pytest.mark.parametrize("case, message", WRAPPER_CASES, ids=[c for c, _ in WRAPPER_CASES])
def test_bad_wrapper_and_evaluation_settings_are_refused(case, message):
    from sb3_pointcloud import CollisionFreeWrapper
    from sb3_pointcloud.evaluation import EpsilonGreedy, GainFirst, LoopBreaker
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    build = {
        "on_illegal": lambda: CollisionFreeWrapper(SearchCoverageEnv(sensor_resolution=(8, 6)), on_illegal="x"),
        "no masks": lambda: CollisionFreeWrapper(_cartpole()),
        "epsilon -0.1": lambda: EpsilonGreedy(object(), -0.1, 6),
        "epsilon nan": lambda: EpsilonGreedy(object(), float("nan"), 6),
        "loop breaker": lambda: LoopBreaker(object(), 6),
        "gain-first": lambda: GainFirst(make_baseline("greedy", SearchCoverageEnv(sensor_resolution=(8, 6))), 1.0, 6),
    }[case]
    with pytest.raises(ValueError, match=re.escape(message)):
        build()


def _bad_zip(tmp_path, kind):
    import zipfile

    path = tmp_path / f"{kind}.zip"
    if kind == "text":
        path.write_text("hello")
    elif kind != "missing":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("data" if kind == "bad json" else "other", "{not json")
    return str(path)


MODEL_FILE_CASES = [
    (reader, kind, message)
    for reader in ("load_model", "model_env_options", "load_agent")
    for kind, message in (("missing", "does not exist"), ("text", "is not an SB3 model zip"),
                          ("no data", "is not an SB3 model zip (no readable 'data' entry"),
                          ("bad json", "is not an SB3 model zip (no readable 'data' entry"))
]


@pytest.mark.parametrize("reader, kind, message", MODEL_FILE_CASES, ids=[f"{r}-{k}" for r, k, _ in MODEL_FILE_CASES])
def test_a_file_that_is_not_a_model_is_named_before_anything_is_unpickled(reader, kind, message, tmp_path):
    from sb3_pointcloud import evaluation, model_files
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    path = _bad_zip(tmp_path, kind)
    call = {"load_model": lambda: evaluation.load_model(path),
            "model_env_options": lambda: model_files.model_env_options(path),
            "load_agent": lambda: evaluation.load_agent(path, SearchCoverageEnv(sensor_resolution=(8, 6)))}[reader]
    with pytest.raises(ValueError, match=re.escape(message)):
        call()


REPORT_CASES = [
    ("t_interval", "t_interval needs at least one score, got an empty array"),
    ("iqm", "iqm needs at least one score"),
    ("probability_of_improvement", "probability_of_improvement (x) needs at least one score"),
    ("staged_folder", "is a file, not a results folder: it is left as it is"),
]


@pytest.mark.parametrize("case, message", REPORT_CASES, ids=[c for c, _ in REPORT_CASES])
def test_reports_refuse_nothing_to_report_and_a_file_in_place_of_their_folder(case, message, tmp_path):
    from sb3_pointcloud import io, stats

    (tmp_path / "afile").write_text("keep me")

    def staged():
        with io.staged_folder(str(tmp_path / "afile"), ("summary.json",)):
            pass

    call = {"t_interval": lambda: stats.t_interval(np.array([])), "iqm": lambda: stats.iqm(np.array([])),
            "probability_of_improvement": lambda: stats.probability_of_improvement(np.array([]), np.ones(3)),
            "staged_folder": staged}[case]
    with pytest.raises(ValueError, match=re.escape(message)):
        call()
    assert (tmp_path / "afile").read_text() == "keep me"


WORKER_CASES = [
    ({"heartbeat": 0}, "--heartbeat must be >= 1, got 0"),
    ({"heartbeat": 5, "grace_period": 5}, "--grace-period (5 s) must exceed --heartbeat (5 s)"),
    ({"grace_period": -1}, "--grace-period must be >= 1, got -1"),
    ({"max_retry": -1}, "--max-retry must be >= 0, got -1"),
    ({"n_trials": 0}, "--n-trials must be >= 1, got 0"),
]


@pytest.mark.parametrize("kw, message", WORKER_CASES, ids=[str(k) for k, _ in WORKER_CASES])
def test_bad_study_worker_settings_are_refused(kw, message):
    from types import SimpleNamespace

    from sb3_pointcloud.study.settings import check_worker_args

    args = SimpleNamespace(**{"heartbeat": 5, "grace_period": 60, "max_retry": 1, "n_trials": None, **kw})
    with pytest.raises(ValueError, match=re.escape(message)):
        check_worker_args(args)


@pytest.mark.parametrize("args, message", [
    (["evaluate", "--agents", "greedy", "--steps", "0"], "--steps must be >= 1, got 0"),
    (["evaluate", "--agents", "greedy", "--episodes", "-3"], "--episodes must be >= 1, got -3"),
    (["evaluate", "--agents", "greedy", "--gain-first", "-1"], "--gain-first must be a finite number of points >= 0"),
    (["evaluate", "--agents", "greedy", "--gain-first", "nan"], "--gain-first must be a finite number of points >= 0"),
    (["evaluate", "--agents", "greedy", "--seed", "-1"], "--seed must be >= 0"),
    (["record-episode", "--agent", "greedy", "--seed", "-2"], "--seed must be >= 0"),
    (["evaluate", "--agents", "missing.zip", "--episodes", "1", "--steps", "1"], "model file 'missing.zip' does not exist"),
    (["evaluate", "--agents", "greedy", "--env", "NoSuch-v0", "--episodes", "1", "--steps", "1"], "--env 'NoSuch-v0'"),
    (["record-episode", "--agent", "nosuch", "--steps", "2"], "--agent 'nosuch': unknown baseline 'nosuch'"),
    (["plot-training", "missinglogs"], "no *monitor.csv under 'missinglogs'"),
    (["train", "--algo", "rainbow", "--env", "NoSuch-v0"], "NoSuch-v0 not found in gym registry"),
])
def test_more_cli_mistakes_get_one_line(args, message, tmp_path):
    out = _cli(*args, cwd=tmp_path)
    assert out.returncode != 0 and message in out.stderr, out.stderr[-2000:]
    assert "Traceback" not in out.stderr


REDACT_CASES = [
    ("--storage postgresql://ana:s3cret@db.lan/runs", "--storage postgresql://ana:***@db.lan/runs"),
    ("postgresql+psycopg2://ana:s3cret@db.lan:5432/runs", "postgresql+psycopg2://ana:***@db.lan:5432/runs"),
    ("mysql://root:s3cret@localhost/db", "mysql://root:***@localhost/db"),
    ("a postgres://u:s3cret@h/d and b postgres://v:s3cret@h/e", "a postgres://u:***@h/d and b postgres://v:***@h/e"),
    ("postgresql://ana@db.lan/runs", "postgresql://ana@db.lan/runs"),  # no password: unchanged
    ("sqlite:///study.db", "sqlite:///study.db"),  # unchanged
]


@pytest.mark.parametrize("text, expected", REDACT_CASES, ids=[t for t, _ in REDACT_CASES])
def test_passwords_in_urls_are_redacted_and_the_rest_is_kept(text, expected):
    from sb3_pointcloud.credentials import redact

    assert redact(text) == expected and "s3cret" not in redact(text)


def test_a_postgres_password_moves_to_pgpassword_and_leaves_argv(monkeypatch):
    from sb3_pointcloud.credentials import hide_storage_passwords

    monkeypatch.delenv("PGPASSWORD", raising=False)
    monkeypatch.setattr(sys, "argv", ["x", "--storage", "postgresql://ana:s3cret@h/d"])
    out = hide_storage_passwords(["--storage", "postgresql://ana:s3cret@h/d"])
    assert out == ["--storage", "postgresql://ana@h/d"] and os.environ["PGPASSWORD"] == "s3cret"
    assert "s3cret" not in " ".join(sys.argv)
    with pytest.raises(SystemExit, match="differs from PGPASSWORD"):
        hide_storage_passwords(["--storage", "postgresql://ana:other@h/d"])


JOURNAL_LINES = [b'{"op_code": 0, "worker_id": "a", "study_name": "s", "directions": [1]}',
                 b'{"op_code": 4, "worker_id": "a", "study_id": 0, "datetime_start": null}']
JOURNAL_CASES = [  # (case, content, dropped lines, or the refusal's message)
    ("torn last line", b"\n".join(JOURNAL_LINES) + b'\n{"op_code": 5, "wor', [3]),
    ("no record in the middle", JOURNAL_LINES[0] + b"\n{}\n" + JOURNAL_LINES[1] + b"\n", [2]),
    ("garbage line", JOURNAL_LINES[0] + b"\n\x00\x00garbage\n" + JOURNAL_LINES[1] + b"\n", "line 2: not JSON"),
    ("garbage and torn", JOURNAL_LINES[0] + b"\nnot json\n" + JOURNAL_LINES[1] + b"\n{", "line 2: not JSON"),
    ("a last record missing its newline", b"\n".join(JOURNAL_LINES), []),
    ("intact", b"\n".join(JOURNAL_LINES) + b"\n", []),
    ("empty", b"", []),
]


@pytest.mark.parametrize("case, content, dropped", JOURNAL_CASES, ids=[c for c, _, _ in JOURNAL_CASES])
def test_a_damaged_journal_loses_only_its_unreadable_records(case, content, dropped, tmp_path):
    import warnings

    from sb3_pointcloud.study.storage import repair_journal

    path = tmp_path / "journal.log"
    path.write_bytes(content)
    if isinstance(dropped, str):  # refused: nothing changes, no backup
        with pytest.raises(ValueError, match=dropped):
            repair_journal(str(path))
        assert path.read_bytes() == content and not list(tmp_path.glob("journal.log.damaged-*"))
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert repair_journal(str(path)) == dropped
    kept = [line for line in path.read_bytes().split(b"\n") if line]
    assert kept == [line for line in JOURNAL_LINES if line in content]  # every whole record stays, in order
    changed = dropped or (content and not content.endswith(b"\n"))
    backups = list(tmp_path.glob("journal.log.damaged-*"))
    assert len(backups) == (1 if changed else 0) and len(caught) == (1 if changed else 0)
    if dropped:
        assert backups[0].read_bytes() == content and f"line(s) {dropped}" in str(caught[0].message)


def test_a_url_encoded_password_is_decoded_as_sqlalchemy_does(monkeypatch):
    from sqlalchemy.engine import make_url

    from sb3_pointcloud.credentials import hide_storage_passwords

    monkeypatch.delenv("PGPASSWORD", raising=False)
    url = "postgresql://ana:p%40ss%3Aw%2Frd@db.lan:5432/runs"
    out = hide_storage_passwords(["study", "--storage", url])
    assert os.environ["PGPASSWORD"] == make_url(url).password == "p@ss:w/rd"
    assert out == ["study", "--storage", "postgresql://ana@db.lan:5432/runs"]


def test_a_password_on_the_command_line_is_gone_from_the_process_after_a_re_exec(monkeypatch):
    from sb3_pointcloud import cli

    monkeypatch.delenv("PGPASSWORD", raising=False)
    monkeypatch.delenv(cli.REEXEC_MARK, raising=False)
    monkeypatch.setattr(sys, "argv", ["sb3-pointcloud", "study-report", "--storage", "postgresql://ana:s3cret@h/db"])
    calls = []

    def fake_execv(path, args):
        calls.append(args)
        raise SystemExit(0)

    monkeypatch.setattr(cli.os, "execv", fake_execv)
    with pytest.raises(SystemExit):
        cli.main()
    assert calls and not any("s3cret" in a for a in calls[0]) and "postgresql://ana@h/db" in calls[0]
    assert os.environ["PGPASSWORD"] == "s3cret" and os.environ[cli.REEXEC_MARK] == "1"


def test_an_unreachable_database_is_one_line_with_its_host_and_no_password(tmp_path):
    pytest.importorskip("psycopg")
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = _cli("study-report", "--study-dir", str(tmp_path), "--storage", f"postgresql://ana:s3cret@127.0.0.1:{port}/db",
               cwd=tmp_path)
    assert out.returncode != 0 and "Traceback" not in out.stderr, out.stderr[-2000:]
    assert "cannot reach the database" in out.stderr and "127.0.0.1" in out.stderr and "s3cret" not in out.stderr
    assert len(out.stderr.strip().splitlines()) <= 3, out.stderr


@pytest.mark.parametrize("error, shown", [
    (TypeError("unsupported operand"), "TypeError: unsupported operand"),
    (KeyError("n_atoms"), "KeyError: 'n_atoms'"),
    (AssertionError("the trained_agent must be a valid path"), "AssertionError: the trained_agent must be a valid path"),
    (MemoryError(), "MemoryError"),
    (ValueError("bad value\nsecond line"), "bad value"),
])
def test_every_user_error_class_is_one_line_and_debug_shows_the_traceback(monkeypatch, error, shown):
    from sb3_pointcloud import cli

    def boom(argv):
        raise error

    monkeypatch.setattr(cli, "_dispatch", boom)
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate"])
    assert str(exc.value) == f"sb3-pointcloud evaluate: error: {shown} (--debug shows the traceback)"
    with pytest.raises(type(error)):
        cli.main(["evaluate", "--debug"])
