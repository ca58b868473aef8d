"""The experiments layer's entry points, shared by the CLI, the study and the scripts.

- :func:`train`: one training run through rl_zoo3's pipeline with our registrations
  (``python -m sb3_pointcloud train ...`` and every ``study`` trial call it);
- :func:`make_env` and :func:`parse_kwargs`: the env of an evaluation, from an id and zoo-style
  ``key:value`` pairs.

Errors a user can fix are ``SystemExit`` with a one-line message that names the flag.
"""

from __future__ import annotations

import ast
import os
import sys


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


def pop_option(argv: list[str], name: str) -> str | None:
    if name in argv:
        i = argv.index(name)
        if i + 1 >= len(argv):
            raise SystemExit(f"{name} needs a value")
        value = argv[i + 1]
        del argv[i : i + 2]
        return value
    return None


def option_values(argv: list[str], *names: str) -> list[str]:
    """Every value given to the flags ``names``, as ``NAME VALUE`` or ``NAME=VALUE`` (and ``-nVALUE``
    for a one-letter flag), in order."""
    values = []
    for i, item in enumerate(argv):
        for name in names:
            if item == name:
                values.append(argv[i + 1] if i + 1 < len(argv) else "")
            elif item.startswith(name + "="):
                values.append(item[len(name) + 1:])
            elif len(name) == 2 and not name.startswith("--") and item.startswith(name) and not item.startswith("--"):
                values.append(item[2:])
    return values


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
    if not os.path.isfile(path):
        raise SystemExit(f"-i {path!r}: no such model file")
    buffer = os.path.join(os.path.dirname(path), "replay_buffer.pkl")
    if not os.path.isfile(buffer):
        print(f"WARNING: -i {path!r} has no replay_buffer.pkl beside it: training resumes with an EMPTY replay "
              "buffer (learning_starts applies again only to a fresh run)", file=sys.stderr, flush=True)


def train(argv: list[str]) -> int:
    """Train as ``python -m sb3_pointcloud train ARGV`` does: rl_zoo3's ``train`` with our
    algorithms, samplers, masked evaluation and shipped configs (``--preset``, ``--arch``)."""
    import search_coverage_envs  # noqa: F401  (registers the env ids in this process)

    from .zoo import ZooPatchError, patched_zoo

    argv = list(argv)
    check_key_values(argv)
    algo = option(argv, "--algo", default="rainbow")
    if "--algo" not in argv:
        argv = ["--algo", algo, *argv]
    try:
        with patched_zoo():
            return _zoo_train(argv, algo)
    except ZooPatchError as err:
        raise SystemExit(str(err)) from None


def _zoo_train(argv: list[str], algo: str) -> int:
    from rl_zoo3.train import train as zoo_train

    from .zoo import ZOO_ALGOS, config_path, preset_config

    preset, arch = pop_option(argv, "--preset"), pop_option(argv, "--arch")
    for n in option_values(argv, "-n", "--n-timesteps"):  # argparse keeps the last; check every one
        try:
            ok = int(n) >= 1
        except ValueError:
            ok = False
        if not ok:  # the zoo reads any n < 1 as "the config's", silently
            raise SystemExit(f"-n/--n-timesteps must be an integer >= 1 (or left out for the config's), got {n!r}")
    if "--conf-file" not in argv and "-conf" not in argv and algo in ZOO_ALGOS:
        env_id = option(argv, "--env", default="CartPole-v1")
        try:
            conf = (preset_config(algo, env_id, preset, arch, os.path.join("logs", ".configs"))
                    if preset or arch else config_path(algo))
        except ValueError as err:
            raise SystemExit(str(err)) from None
        argv += ["--conf-file", conf]
    elif preset or arch:
        raise SystemExit("--preset / --arch apply to our shipped configs; drop --conf-file to use them")
    resume = option(argv, "-i", "--trained-agent")
    if resume:
        check_resume(resume)
    sys.argv = ["sb3-pointcloud train", *argv]
    zoo_train()
    return 0
