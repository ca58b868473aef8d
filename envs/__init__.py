"""The search-and-coverage simulator: numpy only, no torch.

Importing the package registers the env ids with gymnasium (idempotently, so re-imports and
subprocesses are safe). String entry points keep the import light.
"""

from gymnasium.envs.registration import register, registry

from .config import CLASS_NAMES, FLOOR, OBSTACLE, TARGET, WALL, EnvConfig

# The episode length is gymnasium's TimeLimit (so gym.make(id, max_episode_steps=N) works);
# the env's own limit is off for the registered ids.
MAX_EPISODE_STEPS = EnvConfig.max_episode_steps  # the paper's 65
ENV_IDS = {
    "SearchCoverage-v0": {},
    "SearchCoverage-MultiRoom-v0": {"scene": "multi_room", "n_targets": 3, "max_points": 1024},
    "SearchCoverage-Clutter-v0": {"scene": "clutter", "n_obstacles": 3},
}


def register_envs() -> None:
    for env_id, kwargs in ENV_IDS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point="search_coverage_envs.search_coverage:SearchCoverageEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"max_episode_steps": None, **kwargs},
        )


def register_env_id(env_id: str, **kwargs) -> None:
    """Add an env id of ours (``kwargs``: the env's arguments, e.g. ``scene=...`` of a scene in
    ``scene.SCENES``) to :data:`ENV_IDS` and to gymnasium's registry. Training on it with no
    section of its own in the shipped zoo configs uses the open room's default."""
    if env_id in ENV_IDS or env_id in registry:
        raise ValueError(f"env id {env_id!r} is already registered")
    ENV_IDS[env_id] = dict(kwargs)
    register_envs()


register_envs()


def __getattr__(name):  # lazy, so `import search_coverage_envs` stays cheap
    if name == "SearchCoverageEnv":
        from .search_coverage import SearchCoverageEnv

        return SearchCoverageEnv
    raise AttributeError(name)


__all__ = ["SearchCoverageEnv", "ENV_IDS", "register_envs", "register_env_id", "CLASS_NAMES", "WALL", "FLOOR", "TARGET", "OBSTACLE"]
