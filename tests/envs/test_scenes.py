"""The scene table: a new scene is one entry (register_scene), one env id (register_env_id) and
its tests, shown here with a toy corridor that the env, gymnasium's checker and the zoo configs
all accept without another file changing."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import search_coverage_envs
from search_coverage_envs import scene


def _corridor() -> np.ndarray:
    walls = np.zeros((7, 15), dtype=bool)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    walls[3, 4:11] = True  # a wall down the middle, open at both ends
    return walls


@pytest.fixture
def corridor():
    """The toy scene and its id in the real tables (every module reads those), taken out after."""
    scene.register_scene("toy_corridor", _corridor, obstacles=1)
    search_coverage_envs.register_env_id("SearchCoverage-ToyCorridor-v0", scene="toy_corridor", n_targets=1)
    try:
        yield "SearchCoverage-ToyCorridor-v0"
    finally:
        scene.SCENES.pop("toy_corridor", None)
        search_coverage_envs.ENV_IDS.pop("SearchCoverage-ToyCorridor-v0", None)
        gym.envs.registry.pop("SearchCoverage-ToyCorridor-v0", None)


def test_a_registered_scene_is_a_working_env(corridor):
    env = gym.make(corridor, max_episode_steps=20, sensor_resolution=(80, 48))
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    assert base.grid_shape == (7, 15) and base.config.scene.n_obstacles == 1  # the table's default
    for _ in range(20):
        obs, reward, term, trunc, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
        if term or trunc:
            break
    assert np.isfinite(obs).all()


def test_a_new_scene_trains_with_the_open_rooms_default_section(corridor):
    from sb3_pointcloud import zoo

    assert zoo.config_section("rainbow", corridor) == zoo.config_section("rainbow", "SearchCoverage-v0")


def test_bad_scenes_and_ids_are_refused(corridor):
    with pytest.raises(ValueError, match="already registered"):
        scene.register_scene("toy_corridor", _corridor)
    with pytest.raises(ValueError, match="closed border"):
        scene.register_scene("open", lambda: np.zeros((5, 5), dtype=bool))
    with pytest.raises(ValueError, match="already registered"):
        search_coverage_envs.register_env_id(corridor, scene="toy_corridor")
    with pytest.raises(ValueError, match="scene must be one of .*'toy_corridor'"):
        search_coverage_envs.SearchCoverageEnv(scene="toy_corrido")
