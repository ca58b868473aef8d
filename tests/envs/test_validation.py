"""Bad input gets a ValueError that names the argument and the value."""

import numpy as np
import pytest

from search_coverage_envs.search_coverage import SearchCoverageEnv

SMALL = {"sensor_resolution": (80, 48)}


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sensor_resolution": (0, 48)}, r"sensor_resolution.*\(0, 48\)"),
        ({"sensor_resolution": (80, -1)}, r"sensor_resolution"),
        ({"background_voxel": 0.0}, r"background_voxel.*0\.0"),
        ({"target_voxel": -0.1}, r"target_voxel.*-0\.1"),
        ({"max_points": 10}, r"max_points=10 is too small"),
        ({"max_points": 0}, r"max_points.*0"),
        ({"n_targets": 200}, r"n_targets \+ n_obstacles = 200"),
        ({"n_targets": -1}, r"n_targets.*-1"),
        ({"sensor_fov": (0.0, 43.0)}, r"sensor_fov.*\(0\.0, 43\.0\)"),
        ({"sensor_fov": (57.0, 180.0)}, r"sensor_fov.*180"),
        ({"scene": "one_rom"}, r"scene.*'one_rom'.*did you mean 'one_room'"),
        ({"sensor_min_range": 5.0, "sensor_max_range": 1.0}, r"sensor_max_range"),
        ({"max_episode_steps": 0}, r"max_episode_steps.*0"),
        ({"dropout": 1.5}, r"dropout.*1\.5"),
        ({"target_height": float("nan")}, r"target_height"),
        ({"render_mode": "human"}, r"render_mode.*'human'"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SearchCoverageEnv(**{**SMALL, **kwargs})


@pytest.mark.parametrize("action", [6, -1, 2.5, "left", None, [0, 1]])
def test_bad_actions_get_a_clear_error(action):
    env = SearchCoverageEnv(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an integer in \[0, 6\)"):
        env.step(action)
    with pytest.raises(ValueError, match="action"):
        env.peek(action)


def test_numpy_integer_actions_are_accepted():
    env = SearchCoverageEnv(**SMALL)
    env.reset(seed=0)
    env.step(np.int64(4))
    env.step(np.array([5]))


@pytest.mark.parametrize(
    "options, match",
    [
        ({"pose": (0, 0, 0)}, r"options\['pose'\]"),
        ({"pose": (3, 3, 7)}, r"options\['pose'\]"),
        ({"targets": [(0, 3)]}, r"options\['targets'\]"),
        ({"targets": [(4, 4), (4, 4)]}, r"distinct"),
        ({"colour": 1}, r"unknown \['colour'\]"),
    ],
)
def test_bad_reset_options(options, match):
    env = SearchCoverageEnv(**SMALL)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_methods_before_reset_explain_themselves():
    env = SearchCoverageEnv(**SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.action_masks()


def test_constructor_defaults_are_the_config_dataclasses_defaults():
    """Each env default is written once, in envs/config.py: the constructor's equal its fields'."""
    import dataclasses
    import inspect

    from search_coverage_envs.config import EnvConfig, MapConfig, MemoryConfig, RewardConfig, SceneConfig, SensorConfig
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    fields = {}
    for prefix, cls in (("", SceneConfig), ("sensor_", SensorConfig), ("", MapConfig), ("", RewardConfig),
                        ("", MemoryConfig), ("", EnvConfig)):
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                fields[prefix + f.name] = f.default
    fields["scene"] = SceneConfig.name
    params = inspect.signature(SearchCoverageEnv.__init__).parameters
    checked = [name for name in params if name in fields and params[name].default is not None]
    assert len(checked) >= 19
    for name in checked:
        assert params[name].default == fields[name], name
