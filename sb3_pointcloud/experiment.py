"""The experiments layer's entry points, shared by the CLI, the study and the scripts.

- :class:`TrainConfig` and :func:`train`: one training run, typed, through rl_zoo3's
  ``ExperimentManager`` with our registrations (``python -m sb3_pointcloud train ...`` parses its
  argv once into a config; every ``study`` trial builds one);
- :func:`make_env` and :func:`parse_kwargs`: the env of an evaluation, from an id and zoo-style
  ``key:value`` pairs.

Errors a user can fix are ``SystemExit`` with a one-line message that names the flag.
"""

from __future__ import annotations

import ast
import os
import sys
import uuid
from dataclasses import dataclass, field, fields


def parse_kwargs(items: list[str] | None) -> dict:
    """zoo-style ``key:value`` pairs; values are Python literals where they parse."""
    out = {}
    for item in items or []:
        if ":" not in item:
            raise SystemExit(f"--env-kwargs expects key:value, got {item!r}")
        key, value = item.split(":", 1)
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def make_env(env_id: str, env_kwargs: dict, steps: int | None = None):
    import gymnasium as gym

    import search_coverage_envs  # noqa: F401  (registers the ids)

    kwargs = dict(env_kwargs)
    if steps is not None:
        kwargs.setdefault("max_episode_steps", steps)
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as err:
        raise SystemExit(f"--env {env_id!r}: {err}") from None


def option(argv: list[str], *names: str, default: str | None = None) -> str | None:
    for name in names:
        if name in argv and argv.index(name) + 1 < len(argv):
            return argv[argv.index(name) + 1]
    return default


KEY_VALUE_FLAGS = ("-params", "--hyperparams", "--env-kwargs", "--eval-env-kwargs")


def check_key_values(argv: list[str]) -> None:
    """The zoo evals ``key:value`` items; check their syntax first, for an error that names them."""
    flag = None
    for item in argv:
        if item.startswith("-") and not _is_number(item):
            flag = item if item in KEY_VALUE_FLAGS else None
            continue
        if flag is None:
            continue
        if ":" not in item:
            raise SystemExit(f"{flag} expects key:value items, got {item!r}")
        key, value = item.split(":", 1)
        try:
            compile(value, f"<{flag} {key}>", "eval")
        except SyntaxError as err:
            raise SystemExit(f"{flag} {key}: {value!r} is not a Python expression ({err.msg})") from None


def _is_number(item: str) -> bool:
    try:
        float(item)
        return True
    except ValueError:
        return False


def check_resume(path: str) -> None:
    """``-i``: the model must exist; say loudly when its replay buffer is not beside it (the zoo
    would go on with an empty buffer without a word)."""
    if not path.endswith(".zip") or not os.path.isfile(path):
        raise SystemExit(f"-i {path!r}: no such model file (a .zip the zoo saved)")
    buffer = os.path.join(os.path.dirname(path), "replay_buffer.pkl")
    if not os.path.isfile(buffer):
        print(f"WARNING: -i {path!r} has no replay_buffer.pkl beside it: training resumes with an EMPTY replay "
              "buffer (learning_starts applies again only to a fresh run)", file=sys.stderr, flush=True)


@dataclass
class TrainConfig:
    """One training run, as ``python -m sb3_pointcloud train`` takes it.

    :param algo: one of rl_zoo3's algorithms, ours included (``rainbow``, ``masked_dqn``, ``masked_qrdqn``)
    :param env: a registered env id
    :param n_timesteps: env steps; None for the config's
    :param seed: the run's seed; -1 draws one
    :param log_folder: the zoo's ``-f`` (runs go to ``<log_folder>/<algo>/<env>_<n>``)
    :param conf_file: a zoo YAML of one's own; None: our shipped ``zoo_configs/<algo>.yml``
    :param preset: a ``<preset>-<env id>`` section of the shipped config (not with ``conf_file``)
    :param arch: the extractor's arch string, over the section's (not with ``conf_file``)
    :param trained_agent: a model .zip to resume from (``-i``); "" for a fresh run
    :param hyperparams: overrides of the section (``-params``), values as Python objects
    :param env_kwargs: the env's arguments (``--env-kwargs``); None for the config's
    :param eval_freq: env steps between masked evaluations (the zoo's ``--eval-freq``)
    :param eval_episodes: episodes per evaluation
    :param num_threads: torch threads, set for the whole process (1, measured best for the CPU
        preset; -1 leaves torch's default)
    :param progress: the zoo's progress bar
    :param zoo: any other rl_zoo3 train option, by its argparse name (``save_freq``, ``vec_env``, ...)
    """

    algo: str = "rainbow"
    env: str = "SearchCoverage-v0"
    n_timesteps: int | None = None
    seed: int = -1
    log_folder: str = "logs"
    conf_file: str | None = None
    preset: str | None = None
    arch: str | None = None
    trained_agent: str = ""
    hyperparams: dict = field(default_factory=dict)
    env_kwargs: dict | None = None
    eval_freq: int = 25_000
    eval_episodes: int = 5
    num_threads: int = 1
    progress: bool = False
    zoo: dict = field(default_factory=dict)

    @classmethod
    def from_argv(cls, argv: list[str]) -> TrainConfig:
        """Parse the train command's argv once, with rl_zoo3's own parser plus ours (no prefixes)."""
        from .zoo import patched_zoo
        from .zoo.parser import train_parser

        check_key_values(argv)
        with patched_zoo():
            parser = train_parser()
        args = vars(parser.parse_args(argv))
        defaults = vars(parser.parse_args([]))
        own = {f.name for f in fields(cls)}
        config = cls(**{k: v for k, v in args.items() if k in own and k not in ("hyperparams", "zoo")},
                     hyperparams=dict(args.get("hyperparams") or {}))
        config.zoo = {k: v for k, v in args.items() if k not in own and v != defaults[k]}
        return config

    def check(self) -> None:
        """Refuse a setting before anything runs, with the flag's name and the value."""
        from .checks import check_number

        try:
            if self.n_timesteps is not None:  # the zoo reads any n < 1 as "the config's", silently
                check_number("-n/--n-timesteps", self.n_timesteps, 1, integer=True)
            check_number("--seed", self.seed, -1, integer=True)
            check_number("--eval-freq", self.eval_freq, -1, integer=True)
            check_number("--eval-episodes", self.eval_episodes, 1, integer=True)
            check_number("--num-threads", self.num_threads, -1, integer=True)
        except ValueError as err:
            raise SystemExit(str(err)) from None
        if self.num_threads == 0:
            raise SystemExit("--num-threads must be >= 1, or -1 for torch's default, got 0")
        if self.conf_file is not None and (self.preset or self.arch):
            raise SystemExit("--preset / --arch apply to our shipped configs; drop --conf-file to use them")
        if self.conf_file is not None and not os.path.isfile(self.conf_file):
            raise SystemExit(f"--conf-file {self.conf_file!r}: no such file")
        if self.zoo.get("track"):
            raise SystemExit("--track (Weights & Biases) is not supported by sb3-pointcloud train; "
                             "log to TensorBoard with -tb DIR")
        if self.trained_agent:
            check_resume(self.trained_agent)


def train(config: TrainConfig | list[str]) -> int:
    """One training run through rl_zoo3's ``ExperimentManager``, with our algorithms, samplers,
    masked evaluation and shipped configs. ``config`` is a :class:`TrainConfig`, or the train
    command's argv (parsed once by :meth:`TrainConfig.from_argv`)."""
    import search_coverage_envs  # noqa: F401  (registers the env ids in this process)

    from .zoo import ZooPatchError, patched_zoo

    if not isinstance(config, TrainConfig):
        config = TrainConfig.from_argv(list(config))
    config.check()
    prepare_storage(config)
    try:
        with patched_zoo():
            return _run(config)
    except ZooPatchError as err:
        raise SystemExit(str(err)) from None


def prepare_storage(config: TrainConfig) -> None:
    """``-optimize --storage FILE.log``: repair the Optuna journal first, as a study's is (a torn
    line there made the zoo fail with a bare "Expecting value")."""
    storage = config.zoo.get("storage")
    if isinstance(storage, str) and storage.endswith(".log") and os.path.isfile(storage):
        from .study.storage import prepare_journal

        try:
            prepare_journal(storage)
        except ValueError as err:
            raise SystemExit(f"--storage {storage!r}: {err}") from None


def _conf_file(config: TrainConfig) -> str | None:
    from .zoo import ZOO_ALGOS, config_path, config_sections, preset_config

    if config.conf_file is not None or config.algo not in ZOO_ALGOS:
        if config.preset or config.arch:
            raise SystemExit(f"--preset / --arch apply to our shipped configs (algos {sorted(ZOO_ALGOS)}), "
                             f"not to --algo {config.algo!r}")
        return config.conf_file
    try:
        if config.preset or config.arch or config.env not in config_sections(config.algo):
            # The zoo looks a section up by env id: a preset's (or a new scene's default) is written under it.
            return preset_config(config.algo, config.env, config.preset, config.arch, os.path.join("logs", ".configs"))
        return config_path(config.algo)
    except ValueError as err:
        raise SystemExit(str(err)) from None


def _run(config: TrainConfig) -> int:
    """rl_zoo3's train, from the parsed options: its ExperimentManager does the work."""
    import importlib

    import gymnasium as gym
    import numpy as np
    import torch as th
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3.common.utils import set_random_seed

    from .zoo.parser import train_parser

    parser = train_parser()
    args = parser.parse_args([])  # every zoo option at its default, then ours over it
    for key, value in {**config.zoo, **{f.name: getattr(config, f.name) for f in fields(config)
                                        if f.name != "zoo"}}.items():
        setattr(args, key, value)
    for module in args.gym_packages:
        importlib.import_module(module)
    if args.env not in gym.envs.registry:
        from search_coverage_envs import ENV_IDS

        raise SystemExit(f"--env {args.env!r}: {args.env} not found in gym registry (ours: {', '.join(ENV_IDS)}; "
                         "other packages: --gym-packages)")
    args.conf_file = _conf_file(config)
    args.n_timesteps = -1 if config.n_timesteps is None else config.n_timesteps
    args.hyperparams = dict(config.hyperparams) or None
    if args.seed < 0:
        args.seed = np.random.randint(2**32 - 1, dtype="int64").item()
    set_random_seed(args.seed)
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    print("=" * 10, args.env, "=" * 10)
    print(f"Seed: {args.seed}")
    manager = ExperimentManager(
        args, args.algo, args.env, args.log_folder, args.tensorboard_log, args.n_timesteps, args.eval_freq,
        args.eval_episodes, args.save_freq, args.hyperparams, args.env_kwargs, args.eval_env_kwargs,
        args.trained_agent, args.optimize_hyperparameters, args.storage, args.study_name, args.n_trials,
        args.max_total_trials, args.n_jobs, args.sampler, args.pruner, args.optimization_log_path,
        n_startup_trials=args.n_startup_trials, n_evaluations=args.n_evaluations,
        truncate_last_trajectory=args.truncate_last_trajectory, uuid_str=f"_{uuid.uuid4()}" if args.uuid else "",
        seed=args.seed, log_interval=args.log_interval, save_replay_buffer=args.save_replay_buffer,
        verbose=args.verbose, vec_env_type=args.vec_env, n_eval_envs=args.n_eval_envs,
        no_optim_plots=args.no_optim_plots, device=args.device, config=args.conf_file,
        show_progress=args.progress, trial_id=args.trial_id,
    )
    results = manager.setup_experiment()
    if results is None:
        manager.hyperparameters_optimization()
        return 0
    model, _ = results
    if model is not None:
        manager.learn(model)
        manager.save_trained_model(model)
    return 0
