"""rl_zoo3 integration: our algorithms, their Optuna samplers, our configs and presets.

``ZOO_ALGOS`` and ``SAMPLERS`` are what :func:`sb3_pointcloud.zoo.patches.patched_zoo` puts in
rl_zoo3's registries while our CLI runs, so the zoo's own ``train`` / ``enjoy`` /
``record_video`` run them unchanged. Importing this module changes nothing in rl_zoo3.
"""

from __future__ import annotations

import os
from importlib import resources
from typing import Any

import yaml

from ..algorithms import ALGORITHMS
from ..arch import PAPER_ARCHS, ArchSpec
from ..extractor import CPU_PRESET

ZOO_ALGOS = dict(ALGORITHMS)  # the zoo's --algo names are the registry's
SAMPLER_ARCHS = ("Cs16h2", "Cs32h4", "Cs64h4", "Cs32s16h4")


def config_path(algo: str) -> str:
    """The shipped ``zoo_configs/<algo>.yml`` (inside the package, so wheels carry it)."""
    if algo not in ZOO_ALGOS:
        raise ValueError(f"no shipped config for algo {algo!r}; ours are {sorted(ZOO_ALGOS)}")
    return str(resources.files("sb3_pointcloud") / "zoo_configs" / f"{algo}.yml")


def _sample_common(trial, kind: str) -> dict[str, Any]:
    gamma = 1.0 - trial.suggest_float("one_minus_gamma", 1e-3, 0.05, log=True)
    arch = trial.suggest_categorical("arch", list(SAMPLER_ARCHS))
    n_blocks = len(ArchSpec.parse(arch).blocks)
    extractor = {**CPU_PRESET, "arch": arch, "block_dims": tuple(CPU_PRESET["block_dims"][-1:] * n_blocks)}
    policy_kwargs: dict[str, Any] = {"net_arch": [256], "features_extractor_kwargs": extractor}
    if kind == "qrdqn":
        policy_kwargs["n_quantiles"] = trial.suggest_int("n_quantiles", 8, 64, log=True)
    if kind == "rainbow":
        policy_kwargs.update(n_atoms=trial.suggest_categorical("n_atoms", [21, 51, 101]), v_min=0.0, v_max=415.0,
                             optimizer_kwargs={"eps": 1.5e-4})
    trial.set_user_attr("gamma", gamma)
    return {
        "gamma": gamma,
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "n_steps": trial.suggest_int("n_steps", 1, 5),
        "batch_size": 2 ** trial.suggest_int("batch_size_pow", 4, 7),
        "target_update_interval": trial.suggest_int("target_update_interval", 100, 10_000, log=True),
        "exploration_fraction": trial.suggest_float("exploration_fraction", 0.05, 0.6),
        # The zoo's own samplers replace the whole policy_kwargs; ours carry the extractor too.
        "policy_kwargs": policy_kwargs,
    }


def sample_masked_dqn_params(trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    return _sample_common(trial, "dqn")


def sample_masked_qrdqn_params(trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    return _sample_common(trial, "qrdqn")


def sample_rainbow_params(trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    return _sample_common(trial, "rainbow")


SAMPLERS = {"masked_dqn": sample_masked_dqn_params, "masked_qrdqn": sample_masked_qrdqn_params,
            "rainbow": sample_rainbow_params}


def config_sections(algo: str) -> dict[str, dict[str, Any]]:
    """Every section of the shipped ``<algo>.yml``: env ids and ``<preset>-<env id>``."""
    with open(config_path(algo)) as f:
        return yaml.safe_load(f)


def config_section(algo: str, env_id: str, preset: str | None = None) -> dict[str, Any]:
    """A copy of the shipped ``<algo>.yml``'s section for ``env_id`` (with ``preset``: its
    ``<preset>-<env id>`` section)."""
    configs = config_sections(algo)
    key = f"{preset}-{env_id}" if preset else env_id
    if key not in configs and not preset and DEFAULT_ENV in configs:
        from search_coverage_envs import ENV_IDS

        if env_id in ENV_IDS:  # a scene of ours without a section: the open room's default
            return dict(configs[DEFAULT_ENV])
    if key not in configs:
        if preset:
            options = sorted({k.rsplit("-" + env_id, 1)[0] for k in configs if k.endswith(env_id) and k != env_id})
            raise ValueError(f"no preset {preset!r} for {env_id!r} in {config_path(algo)}; presets: {options or 'none'}")
        raise ValueError(f"no section for env {env_id!r} in {config_path(algo)}; sections: {sorted(configs)}")
    return dict(configs[key])


# The names our YAML strings may use beyond Python's literals: the CPU preset is spelled once, in
# extractor.CPU_PRESET, and the configs write `dict(CPU_PRESET, raster_size=27)`. patched_zoo()
# gives the zoo's eval the same names.
CONFIG_NAMES: dict[str, Any] = {"dict": dict, "CPU_PRESET": CPU_PRESET}
DEFAULT_ENV = "SearchCoverage-v0"  # the section a new scene of ours trains with until it has its own


def config_kwargs(section: dict[str, Any], name: str) -> dict[str, Any]:
    """A ``dict(...)`` string of a config section (``policy_kwargs``, ``replay_buffer_kwargs``), as
    the zoo evaluates it; ``{}`` where the section has none."""
    return eval(section.get(name, "dict()"), dict(CONFIG_NAMES))  # noqa: S307 - our own shipped YAML


def preset_config(algo: str, env_id: str, preset: str | None, arch: str | None, out_dir: str) -> str:
    """A config file for the zoo: ``preset`` (e.g. ``paper``) and ``arch`` applied to ``env_id``.

    The zoo looks up hyperparameters by env id, so a preset's section is written under it.
    """
    key = f"{preset}-{env_id}" if preset else env_id
    section = config_section(algo, env_id, preset)
    if arch:
        spec = ArchSpec.parse(arch)
        pk = config_kwargs(section, "policy_kwargs")
        pk.setdefault("features_extractor_kwargs", {})["arch"] = str(spec)
        section["policy_kwargs"] = repr(pk)
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{algo}-{key}{'-' + arch if arch else ''}.yml")
    with open(path, "w") as f:
        yaml.safe_dump({env_id: section}, f, sort_keys=False)
    return path


__all__ = ["CONFIG_NAMES", "config_path", "config_sections", "config_section", "config_kwargs", "preset_config",
           "ZOO_ALGOS", "SAMPLERS", "PAPER_ARCHS"]
