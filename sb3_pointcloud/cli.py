"""``python -m sb3_pointcloud <command>`` (console script ``sb3-pointcloud``).

- ``train``, ``enjoy``, ``record-video``: rl_zoo3's own commands, with our algorithms
  (``masked_dqn``, ``masked_qrdqn``, ``rainbow``) and samplers registered, and our
  ``zoo_configs/<algo>.yml`` as the default ``--conf-file``. Every zoo flag passes through.
  Ours on top: ``--preset NAME`` (e.g. ``paper``, ``paper-arch``) and ``--arch STRING`` for
  train; ``enjoy`` and ``record-video`` play our models masked (the deployed policy), or the
  unmasked argmax with ``--unmasked``.
- ``evaluate`` (the paper's protocol), ``plot-training`` (learning curves from monitor logs)
  and ``record-episode`` (trajectory figure, GIF, PLY).
- ``study`` (a grid of training runs as one Optuna study, :mod:`sb3_pointcloud.study`) and
  ``study-report`` (its figures and rliable aggregates, :mod:`sb3_pointcloud.study_report`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

from .experiment import check_key_values, make_env, parse_kwargs, train
from .io import staged_folder
from .model_files import play_env_kwargs

EVALUATE_FILES = ("episodes.csv", "summary.json", "comparison.png")
EPISODE_FILES = ("trajectory.png", "episode.gif", "cloud.ply")


def check_out_dir(flag: str, path: str, overwrite: bool | None = None, names: tuple[str, ...] = (),
                  own_folder: bool = True) -> None:
    """Refuse an output folder that is a file, a symlink, or one that cannot be made, before any
    work starts; with ``own_folder`` (a command's results folder) also a folder that holds more
    than results (the working directory, the home folder, a folder above the working directory);
    with ``overwrite=False``, also one that already holds any of the command's files ``names``."""
    if os.path.islink(path.rstrip(os.sep) or path):
        raise SystemExit(f"{flag} {path!r} is a symlink: give the folder itself")
    if os.path.exists(path) and not os.path.isdir(path):
        raise SystemExit(f"{flag} {path!r} is a file; it must be a folder (it gets several files)")
    real, cwd = os.path.realpath(path), os.path.realpath(os.getcwd())
    shared = real in (cwd, os.path.realpath(os.path.expanduser("~")), os.path.realpath(os.sep)) \
        or cwd.startswith(real.rstrip(os.sep) + os.sep)
    if own_folder and shared:
        raise SystemExit(f"{flag} {path!r} is the working directory, the home folder or a folder above them: "
                         "give a folder of its own for the results")
    if overwrite is False and os.path.isdir(path) and any(os.path.exists(os.path.join(path, n)) for n in names):
        raise SystemExit(f"{flag} {path!r} already holds results; pass --overwrite to replace them "
                         f"({', '.join(names)}; nothing else in it is touched)")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise SystemExit(f"{flag} {path!r}: cannot create the folder ({err.strerror})") from None
    if not os.access(path, os.W_OK):
        raise SystemExit(f"{flag} {path!r}: the folder is not writable")


def check_out_file(flag: str, path: str) -> None:
    """Refuse an output file path that is a folder or whose folder cannot be made."""
    if os.path.isdir(path):
        raise SystemExit(f"{flag} {path!r} is a folder; give a file name such as training.png")
    check_out_dir(flag, os.path.dirname(os.path.abspath(path)), own_folder=False)  # a file may go anywhere


def cmd_evaluate(args) -> int:
    from tqdm.auto import tqdm

    from .evaluation import EpsilonGreedy, GainFirst, LoopBreaker, agent_labels, load_agent, run_agent, write_results

    if not 0.0 <= args.epsilon <= 1.0:
        raise SystemExit(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if args.gain_first is not None and not (math.isfinite(args.gain_first) and args.gain_first >= 0):
        raise SystemExit(f"--gain-first must be a finite number of points >= 0, got {args.gain_first}")
    check_out_dir("--out", args.out, overwrite=args.overwrite, names=EVALUATE_FILES)
    env_kwargs = parse_kwargs(args.env_kwargs)
    try:
        labels = agent_labels(args.agents)
    except ValueError as err:
        raise SystemExit(f"--agents: {err}") from None
    runs = {}
    with tqdm(total=len(args.agents) * args.episodes * args.steps, unit="step", disable=args.no_progress) as bar:
        for spec, label in zip(args.agents, labels):
            env = make_env(args.env, play_env_kwargs(env_kwargs, spec, args.steps), args.steps)
            try:
                agent = load_agent(spec, env, seed=args.seed)
            except ValueError as err:
                raise SystemExit(f"--agents {spec!r}: {err}") from None
            if args.plan is not None and spec.endswith(".zip"):
                planner = _planner(args.plan, agent, env, spec)
                agent, label = planner, f"{label} (plan={planner.name})"
            if args.gain_first is not None and spec.endswith(".zip"):
                try:
                    agent = GainFirst(agent, args.gain_first, env.action_space.n)
                except ValueError as err:
                    raise SystemExit(f"--gain-first with {spec!r}: {err}") from None
                label += f" (gain-first={args.gain_first:g})"
            if args.break_loops and spec.endswith(".zip"):
                agent = LoopBreaker(agent, env.action_space.n)
                label += " (break-loops)"
            if args.epsilon > 0 and spec.endswith(".zip"):
                agent = EpsilonGreedy(agent, args.epsilon, env.action_space.n, seed=args.seed)
                label += f" (eps={args.epsilon:g})"
            bar.set_description(label)
            runs[label] = run_agent(agent, env, args.episodes, args.steps, seed=args.seed, progress=bar)
    meta = {"env": args.env, "env_kwargs": env_kwargs, "episodes": args.episodes, "steps": args.steps,
            "epsilon": args.epsilon, "break_loops": args.break_loops, "gain_first": args.gain_first, "plan": args.plan}
    with staged_folder(args.out, EVALUATE_FILES) as stage:  # replaces our files only
        summary = write_results(runs, stage, args.seed, meta)
    print(f"{'agent':24s} {'points@' + str(args.steps):>16s} {'IQM':>8s} {'AUC':>14s} {'1st target':>10s} {'coll':>5s}")
    for name, s in summary["agents"].items():
        fp, auc, ft = s["final_points"], s["auc"], s["time_to_first_target"]["mean"]
        print(f"{name:24s} {fp['mean']:9.1f} ± {fp['ci95']:4.1f} {fp['iqm']:8.1f} {auc['mean']:8.1f} ± {auc['ci95']:3.1f}"
              f" {ft if ft is not None else float('nan'):10.1f} {s['collisions']:5d}")
    print(f"wrote {os.path.join(args.out, 'episodes.csv')}, summary.json, comparison.png")
    return 0


def _planner(name: str, agent, env, spec: str):
    from .planner import make_planner

    try:
        return make_planner(name or None, agent, env)
    except ValueError as err:
        raise SystemExit(f"--plan with {spec!r}: {err}") from None


def _add_distill(sub) -> None:
    from .distill import DistillConfig
    from .planner import DEFAULT_PLANNER

    p = sub.add_parser("distill", help="train a model to act like the seen-map planner (DAgger; reads only observations)")
    p.add_argument("model", help="a saved model (.zip) of ours, e.g. a main-job seed's final model")
    p.add_argument("--out", required=True, help="the folder for model.zip, distill.json and the state to resume from "
                                                "(rerun the same command to go on after a kill; a larger --rounds adds rounds)")
    p.add_argument("--env", default="SearchCoverage-v0")
    p.add_argument("--plan", default=DEFAULT_PLANNER, metavar="NAME", help=f"the teacher planner (default {DEFAULT_PLANNER})")
    helps = {"rounds": "DAgger rounds; round 0 lets the teacher act", "episodes": "episodes collected per round",
             "steps": "steps per episode", "updates": "gradient steps after each round",
             "batch_size": "states per gradient step", "learning_rate": "Adam's step size",
             "margin": "points by which the teacher's action must lead the others' Q",
             "anchor": "weight of the squared drift from the frozen model's Q",
             "seed": "the first layout, reset(seed=SEED..); away from the protocol's 0-99 and the tuning 1000-1029"}
    defaults = DistillConfig()
    for field in dataclasses.fields(DistillConfig):
        value = getattr(defaults, field.name)
        p.add_argument("--" + field.name.replace("_", "-"), type=type(value), default=value,
                       help=f"{helps[field.name]} (default {value:g})")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_distill)


def cmd_distill(args) -> int:
    import torch as th

    from .distill import DistillConfig, distill
    from .evaluation import check_model_fits, load_model
    from .planner import parse_rule

    try:
        config = DistillConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(DistillConfig)})
        parse_rule(args.plan)
    except ValueError as err:
        raise SystemExit(f"distill: {err}") from None
    try:
        student = load_model(args.model)
    except ValueError as err:
        raise SystemExit(f"distill {args.model!r}: {err}") from None
    if not hasattr(student, "masked_argmax"):
        raise SystemExit(f"distill {args.model!r}: a {type(student).__name__} has no Q-values to distil into")
    check_out_dir("--out", args.out)
    th.set_num_threads(1)
    env = make_env(args.env, play_env_kwargs({}, args.model, config.steps), config.steps)
    try:
        check_model_fits(student, env, args.model)
        history = distill(student, env, config, args.plan, out=args.out, teacher_model=load_model(args.model),
                          progress=not args.no_progress)
    except ValueError as err:
        raise SystemExit(f"distill: {err}") from None
    print(f"wrote {os.path.join(args.out, 'model.zip')} after {len(history)} rounds; agreement with the teacher "
          f"on each round's new states: {' '.join(format(h['agreement'], '.3f') for h in history)}")
    return 0


def _add_plan(parser) -> None:
    from .planner import DEFAULT_PLANNER, PLANNERS

    parser.add_argument("--plan", nargs="?", const="", default=None, metavar="NAME",
                        help=f"model agents plan over the map of what they have seen (reads only the observations); "
                             f"--plan alone: {DEFAULT_PLANNER}; NAME: one of {', '.join(PLANNERS)}. Default: off, "
                             "the network alone")


def cmd_plot_training(args) -> int:
    from .plots import plot_training

    check_out_file("--out", args.out)
    try:
        plot_training(args.logdirs, args.out)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    print(f"wrote {args.out}")
    return 0


def cmd_record_episode(args) -> int:
    from .evaluation import load_agent, record_episode
    from .plots import plot_episode, write_gif, write_ply

    check_out_dir("--out", args.out, overwrite=args.overwrite, names=EPISODE_FILES)
    kwargs = play_env_kwargs(parse_kwargs(args.env_kwargs), args.agent, args.steps)
    env = make_env(args.env, {**kwargs, "render_mode": "rgb_array"}, args.steps)
    try:
        agent = load_agent(args.agent, env, seed=args.seed)
    except ValueError as err:
        raise SystemExit(f"--agent {args.agent!r}: {err}") from None
    if args.plan is not None and args.agent.endswith(".zip"):
        agent = _planner(args.plan, agent, env, args.agent)
    frames, info = record_episode(agent, env, args.steps, args.seed, render=True)
    images = [f.pop("image") for f in frames]
    grid = frames[0]["grid_shape"]
    with staged_folder(args.out, EPISODE_FILES) as stage:
        plot_episode(frames, os.path.join(stage, "trajectory.png"))
        write_gif(images, os.path.join(stage, "episode.gif"))
        n = write_ply(frames[-1]["obs"], grid, os.path.join(stage, "cloud.ply"), frames[-1]["layout"])
    print(json.dumps({"steps": len(frames) - 1, "points": n, "targets_found": info["targets_found"],
                      "floor_found": info["floor_found"], "out": args.out}))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .baselines import baseline_names

    p = argparse.ArgumentParser(
        prog="sb3-pointcloud", description="Point-cloud RL for active search and coverage",
        epilog="train, enjoy and record-video are rl_zoo3's commands: sb3-pointcloud train --help lists their flags. "
               "--debug (with any command) shows the traceback of an error instead of its one line",
    )
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("evaluate", help="the paper's protocol: N episodes x T steps per agent")
    e.add_argument("--agents", nargs="+", required=True,
                   help=f"baselines ({baseline_names()}) or model .zip files")
    e.add_argument("--env", default="SearchCoverage-v0")
    e.add_argument("--env-kwargs", nargs="*", default=[], help="key:value pairs, as in the zoo")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--steps", type=int, default=100)
    e.add_argument("--seed", type=int, default=0, help="episode e uses reset(seed=seed + e)")
    e.add_argument("--out", default="results/evaluation")
    e.add_argument("--epsilon", type=float, default=0.0,
                   help="model agents (.zip) act epsilon-greedily over legal actions, as in DQN's evaluation "
                        "(0.05); baselines are not changed. Default 0: deterministic")
    e.add_argument("--break-loops", action="store_true",
                   help="model agents remember the actions they took at each observation of the episode and, "
                        "at a repeated one, take their best least-tried legal action (deterministic)")
    e.add_argument("--gain-first", type=float, default=None, metavar="POINTS",
                   help="model agents with a gain head take the action their head predicts to bring the most "
                        "points while that prediction is at least POINTS, their Q-argmax otherwise (a test-time "
                        "rule; it reads only the observation). Default: off, plain play")
    _add_plan(e)
    e.add_argument("--no-progress", action="store_true")
    e.add_argument("--overwrite", action="store_true",
                   help="replace the results already in --out (its episodes.csv, summary.json, comparison.png only)")
    e.set_defaults(func=cmd_evaluate)

    t = sub.add_parser("plot-training", help="learning curves (paper's EMA 0.99 / 0.997) from monitor logs")
    t.add_argument("logdirs", nargs="+")
    t.add_argument("--out", default="training.png")
    t.set_defaults(func=cmd_plot_training)

    r = sub.add_parser("record-episode", help="trajectory.png, episode.gif and cloud.ply of one episode")
    r.add_argument("--agent", default="greedy",
                   help=f"a baseline ({baseline_names()}) or a model .zip; a model "
                        "plays masked and deterministic, with the memory options it was trained with")
    r.add_argument("--env", default="SearchCoverage-v0")
    r.add_argument("--env-kwargs", nargs="*", default=[], help="key:value pairs, as in the zoo")
    r.add_argument("--steps", type=int, default=100, help="episode length")
    r.add_argument("--seed", type=int, default=0, help="the layout: reset(seed=SEED), as the protocol's episode SEED")
    r.add_argument("--out", default="results/episode", help="folder for trajectory.png, episode.gif, cloud.ply")
    r.add_argument("--overwrite", action="store_true", help="replace the files already in --out")
    _add_plan(r)
    r.set_defaults(func=cmd_record_episode)

    from . import main_job, report, study, study_report

    study.add_parser(sub)
    study_report.add_parser(sub)
    report.add_parser(sub)
    main_job.add_parser(sub)
    _add_distill(sub)
    p.allow_abbrev = False  # no prefixes: `--episode 5` is an error, not --episodes
    for command in sub.choices.values():
        command.allow_abbrev = False
    return p


ZOO_COMMANDS = ("train", "enjoy", "record-video")


def run_zoo(command: str, argv: list[str]) -> int:
    """Delegate to rl_zoo3's own train / enjoy / record_video with our registrations."""
    if command == "train":
        return train(argv)
    import search_coverage_envs  # noqa: F401  (registers the env ids in this process)

    from .zoo import ZooPatchError, patched_zoo

    check_key_values(list(argv))
    # Ours on top of the zoo's flags: --unmasked, and --algo defaulting to rainbow (any form
    # argparse accepts, --algo=X included; no prefixes). The zoo parses the rest.
    ours = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    ours.add_argument("--algo", default="rainbow")
    ours.add_argument("--unmasked", action="store_true", help="play the unmasked argmax")
    ours.add_argument("--plan", nargs="?", const="", default=None, help="play through the seen-map planner")
    known, rest = ours.parse_known_args(list(argv))
    argv, unmasked = ["--algo", known.algo, *rest], known.unmasked
    if known.plan is not None:
        from .planner import DEFAULT_PLANNER, parse_rule

        if unmasked:
            raise SystemExit("--plan plays masked: drop --unmasked")
        try:
            parse_rule(known.plan or DEFAULT_PLANNER)
        except ValueError as err:
            raise SystemExit(f"--plan: {err}") from None
    try:
        with patched_zoo(inference=True, masked=not unmasked, plan=known.plan):
            if command == "enjoy":
                from gymnasium.error import DependencyNotInstalled
                from rl_zoo3.enjoy import enjoy

                sys.argv = ["sb3-pointcloud enjoy", *argv]
                try:
                    enjoy()
                except DependencyNotInstalled as err:
                    if "pygame" not in str(err):
                        raise
                    raise SystemExit("enjoy shows the episode in a pygame window: pip install 'sb3-pointcloud[render]' "
                                     "(pygame), or pass --no-render; without a screen, record-episode draws it to "
                                     "files") from None
                return 0
            import importlib.util
            import runpy

            if importlib.util.find_spec("moviepy") is None:
                raise SystemExit("record-video needs moviepy (SB3's VecVideoRecorder): pip install 'sb3-pointcloud[video]'")
            # rl_zoo3.record_video is a script (its work sits under `if __name__ == "__main__"`).
            sys.argv = ["sb3-pointcloud record-video", *argv]
            runpy.run_module("rl_zoo3.record_video", run_name="__main__", alter_sys=False)
            return 0
    except ZooPatchError as err:
        raise SystemExit(str(err)) from None


# The errors a user's input can cause (a bad value or file, a wrong type, a missing key, a check,
# memory, a database that refuses): one line each, with --debug for the traceback.
USER_ERRORS = (ValueError, OSError, TypeError, KeyError, AssertionError, MemoryError)
REEXEC_MARK = "SB3_POINTCLOUD_REEXEC"


def main(argv: list[str] | None = None) -> int:
    """The CLI. An error that a user's input can cause ends it with one line that names the
    command and the error, no traceback; ``--debug`` (anywhere) shows the traceback.

    A PostgreSQL password in a ``--storage`` URL moves to ``PGPASSWORD``; when it came on the
    process's own command line, the process then re-executes itself without it, so that it is
    not readable in ``/proc/<pid>/cmdline`` (``ps``) while the study runs."""
    from .credentials import hide_storage_passwords, redact

    from_command_line = argv is None
    raw = list(sys.argv[1:] if argv is None else argv)
    argv = hide_storage_passwords(raw)
    if from_command_line and argv != raw and os.environ.get(REEXEC_MARK) != "1":
        os.environ[REEXEC_MARK] = "1"
        sys.stdout.flush()
        sys.stderr.flush()
        os.execv(sys.executable, [sys.executable, "-m", "sb3_pointcloud", *argv])
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        return _dispatch(argv)
    except Exception as err:
        if debug or not _is_user_error(err):
            raise
        command = argv[0] if argv else "sb3-pointcloud"
        raise SystemExit(f"sb3-pointcloud {command}: error: {_one_line(err, redact)} (--debug shows the traceback)") from None


def _is_user_error(err: BaseException) -> bool:
    return isinstance(err, USER_ERRORS) or type(err).__name__ == "OperationalError"  # SQLAlchemy's, lazily


def _one_line(err: BaseException, redact) -> str:
    """The error's first line, its kind named where the message alone would not say it, passwords redacted."""
    if type(err).__name__ == "OperationalError":  # SQLAlchemy: the driver's message names host and cause
        cause = getattr(err, "orig", None) or err
        first = next((line.strip() for line in str(cause).splitlines() if line.strip()), type(err).__name__)
        return redact(f"cannot reach the database: {first}")
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    if isinstance(err, (ValueError, OSError)) and text:
        return redact(text)
    return redact(f"{type(err).__name__}: {text}" if text else type(err).__name__)


def _dispatch(argv: list[str]) -> int:
    if argv and argv[0] in ZOO_COMMANDS:
        return run_zoo(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    for name in ("episodes", "steps"):
        if getattr(args, name, 1) is not None and getattr(args, name, 1) < 1:
            raise SystemExit(f"--{name} must be >= 1, got {getattr(args, name)}")
    if getattr(args, "seed", 0) is not None and getattr(args, "seed", 0) < 0:  # gymnasium's reset refuses it late
        raise SystemExit(f"--seed must be >= 0 (episode e uses reset(seed=seed + e)), got {args.seed}")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
