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
    (["train", "--algo", "rainbow", "--env", "SearchCoverage-v0", "-n", "ten"], "-n/--n-timesteps must be"),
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


@pytest.mark.parametrize("kwargs, message", EXTRACTOR_CASES, ids=[str(k) for k, _ in EXTRACTOR_CASES])
def test_bad_extractor_settings_are_refused_at_construction(kwargs, message):
    from gymnasium import spaces

    from sb3_pointcloud import PointCloudExtractor

    space = {"float64": spaces.Box(-1, 1, (513, 11), np.float64), "2 channels": spaces.Box(-1, 1, (513, 2), np.float32),
             "dict": spaces.Dict({"a": spaces.Box(-1, 1, (513, 11), np.float32)})}.get(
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
