"""A grid of training runs (archs x seeds x other factors) as the trials of one Optuna study.

``python -m sb3_pointcloud study --study-dir results/arch_study --archs Cs32h1 Cs32h8 --seeds 0 1 2``

Each trial is one grid point (Optuna's ``GridSampler``, in the order given: every seed of the
first arch, then the next arch): it trains with the zoo pipeline and
our config for ``--algo`` / ``--env``, the arch and the study's widths put into the policy's
extractor, with masked evaluations every ``--eval-freq`` steps; then it plays the paper's
protocol (``--protocol-episodes`` x ``--protocol-steps``, layouts ``0..N-1``). The trial's value
is the protocol's mean points at the last step; its user attributes hold the learning curves
(the training episodes' returns and the masked evaluations), the protocol's per-layout finals
and AUCs, and its timing, so a report needs only the storage. Files go to
``<study-dir>/runs/<grid point>/``.

Storage: by default a journal file, ``<study-dir>/journal.log``; with ``--storage
postgresql://...`` (or any SQLAlchemy URL) a database, so several workers on one machine or
many take grid points from the same study. Faults:

- A killed worker's grid point runs again: its trial is failed once its heartbeat is older than
  ``--grace-period`` (RDB storage: Optuna's own heartbeat; journal: a heartbeat file per trial
  in ``<study-dir>/heartbeats/``, checked when a worker starts), and Optuna's
  ``RetryHeartbeatStaleTrialCallback`` queues the same grid point again. The rerun resumes from the
  killed run's last checkpoint (model + replay buffer) when there is one.
- A finished trial is never lost: it is in the storage (the journal is append-only), and its
  files are written atomically.
"""

from __future__ import annotations

import ast
import contextlib
import glob
import json
import os
import re
import shutil
import threading
import time
from typing import Any

import numpy as np
import yaml

from .arch import ArchSpec
from .io import atomic_write, atomic_write_bytes

# One reduced width for every arch of the study: the CPU preset's channels, with a
# second block as wide as the first. The paper's widths are embed 64, blocks (128, 256), D 256.
STUDY_WIDTHS = {"k": 20, "embed_dim": 32, "block_dims": (64, 64), "attn_dim": 64, "egocentric": True}
JOURNAL_NAME = "journal.log"
CURVE_POINTS = 200  # the training-return curve is kept at most this many points per trial


def parse_factor(text: str) -> tuple[str, list]:
    """``name=v1,v2,...`` (values as Python literals) -> (name, [v1, v2, ...])."""
    if "=" not in text:
        raise ValueError(f"--factor expects name=v1,v2,..., got {text!r}")
    name, values = text.split("=", 1)
    name = name.strip()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name in ("arch", "seed"):
        raise ValueError(f"--factor name must be a hyperparameter name other than arch/seed, got {name!r}")
    out = []
    for v in values.split(","):
        try:
            out.append(ast.literal_eval(v.strip()))
        except (ValueError, SyntaxError):
            out.append(v.strip())
    if not out or len(set(map(repr, out))) != len(out):
        raise ValueError(f"--factor {name}: give distinct values, got {values!r}")
    return name, out


def grid_key(params: dict[str, Any]) -> str:
    """A folder name for a grid point: ``arch=Cs32h1,seed=0[,name=value...]``."""
    items = [("arch", params["arch"]), ("seed", params["seed"])] + sorted(
        (k, v) for k, v in params.items() if k not in ("arch", "seed"))
    return ",".join(f"{k}={v}" for k, v in items).replace("/", "_").replace(" ", "")


def study_config(args) -> dict:
    """What every worker of a study must agree on (kept as the study's user attribute)."""
    for arch in args.archs:
        ArchSpec.parse(arch)
    if len(set(args.archs)) != len(args.archs) or len(set(args.seeds)) != len(args.seeds):
        raise ValueError(f"--archs and --seeds must be distinct, got {args.archs} and {args.seeds}")
    for name in ("n_timesteps", "eval_freq", "eval_episodes", "protocol_episodes", "protocol_steps"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    widths = dict(STUDY_WIDTHS)
    widths.update(json.loads(args.widths) if args.widths else {})
    factors = dict(parse_factor(f) for f in (args.factor or []))
    return {
        "algo": args.algo, "env": args.env, "archs": list(args.archs), "seeds": [int(s) for s in args.seeds],
        "factors": factors, "n_timesteps": int(args.n_timesteps), "eval_freq": int(args.eval_freq),
        "eval_episodes": int(args.eval_episodes), "protocol_episodes": int(args.protocol_episodes),
        "protocol_steps": int(args.protocol_steps), "widths": {k: list(v) if isinstance(v, tuple) else v
                                                              for k, v in widths.items()},
        "hyperparams": dict(kv.split(":", 1) for kv in (args.hyperparams or [])),
        "env_kwargs": _parse_env_kwargs(args.env_kwargs),
    }


def check_worker_args(args) -> None:
    """The worker's own settings: positive heartbeats, grace periods and trial counts."""
    for name, low in (("heartbeat", 1), ("grace_period", 1), ("max_retry", 0)):
        if getattr(args, name) < low:
            raise ValueError(f"--{name.replace('_', '-')} must be >= {low}, got {getattr(args, name)}")
    if args.grace_period <= args.heartbeat:
        raise ValueError(f"--grace-period ({args.grace_period} s) must exceed --heartbeat ({args.heartbeat} s), or "
                         "a live trial would be taken for a dead one")
    if args.n_trials is not None and args.n_trials < 1:
        raise ValueError(f"--n-trials must be >= 1, got {args.n_trials}")


def check_study_config(config: dict) -> None:
    """Build the env and the model of every arch and factor value once, so that a typo (an algo,
    an env id or kwarg, a factor, a width) is a clear error before the settings are stored."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import search_coverage_envs  # noqa: F401  (registers the ids)

    from .algorithms import ALGORITHMS
    from .zoo import config_kwargs, config_section

    if config["algo"] not in ALGORITHMS:
        raise ValueError(f"--algo must be one of {sorted(ALGORITHMS)}, got {config['algo']!r}")
    section = config_section(config["algo"], config["env"])
    env_kwargs = {**(section.get("env_kwargs") or {}), **config["env_kwargs"]}
    try:
        env = gym.make(config["env"], **env_kwargs)
    except Exception as err:  # noqa: BLE001 - any failure to build is the user's setting
        raise ValueError(f"--env {config['env']!r} with --env-kwargs {config['env_kwargs']}: {err}") from None
    vec = DummyVecEnv([lambda: env])
    cls = ALGORITHMS[config["algo"]]
    choices = [{}] + [{name: v} for name, values in config["factors"].items() for v in values]
    try:
        for arch in config["archs"]:
            for factor in choices[: 1 if arch != config["archs"][0] else None]:
                pk = _policy_kwargs(section, config, arch)
                cls(section["policy"], vec, buffer_size=1, learning_starts=0, policy_kwargs=pk,
                    replay_buffer_kwargs=config_kwargs(section, "replay_buffer_kwargs"), **factor)
    except (TypeError, ValueError) as err:
        where = f"arch {arch}" + (f", --factor {next(iter(factor))}={next(iter(factor.values()))!r}" if factor else "")
        raise ValueError(f"{where}, --widths {config['widths']}: {err}") from None
    finally:
        vec.close()


def _policy_kwargs(section: dict, config: dict, arch: str) -> dict:
    """The shipped config's policy_kwargs with the study's widths and ``arch`` in the extractor."""
    from .zoo import config_kwargs

    pk = config_kwargs(section, "policy_kwargs")
    fe = dict(pk.get("features_extractor_kwargs", {}))
    fe.update({k: tuple(v) if isinstance(v, list) else v for k, v in config["widths"].items()})
    spec = ArchSpec.parse(arch)
    fe["arch"] = str(spec)
    fe["block_dims"] = tuple(fe.get("block_dims", ()))[: max(len(spec.blocks), 1)]
    pk["features_extractor_kwargs"] = fe
    return pk


def _parse_env_kwargs(items) -> dict:
    from .experiment import parse_kwargs

    return parse_kwargs(items)


def search_space(config: dict) -> dict[str, list]:
    return {"arch": config["archs"], "seed": config["seeds"], **config["factors"]}


def ordered_grid_sampler(space: dict[str, list]):
    """Optuna's GridSampler, taking the grid points in the order given (archs as listed, every
    seed of an arch before the next arch) instead of its seeded shuffle: a study stopped early
    then holds complete sets of seeds for the first archs, which the claims need."""
    from optuna.samplers import GridSampler

    class OrderedGridSampler(GridSampler):
        def __init__(self, search_space):
            super().__init__(search_space, seed=0)
            names = sorted(search_space)  # GridSampler's own order of a grid point's values
            rank = {n: {repr(v): i for i, v in enumerate(search_space[n])} for n in names}
            order = ["arch", "seed", *[n for n in names if n not in ("arch", "seed")]]
            self._all_grids.sort(key=lambda g: [rank[n][repr(g[names.index(n)])] for n in order])

        def before_trial(self, study, trial) -> None:
            # GridSampler gives trial n grid point n while n < grid size, and then a random
            # free one: a failed trial and its retry use up two trial numbers for one point, so
            # every point after it would move up and the skipped ones run last. Take the first
            # free point instead (a queued retry keeps its own, as in GridSampler).
            from optuna.trial import TrialState

            if "grid_id" in trial.system_attrs or "fixed_params" in trial.system_attrs:
                return
            trials = study._storage.get_all_trials(study._study_id, deepcopy=False)
            held = {t.system_attrs["grid_id"]: t.state for t in trials if "grid_id" in t.system_attrs
                    and t.number != trial.number and (t.state.is_finished() or t.state in (TrialState.RUNNING,
                                                                                           TrialState.WAITING))}
            grids = range(len(self._all_grids))
            free = [g for g in grids if g not in held]
            # All started: as GridSampler, one not finished yet (the study then stops), else any.
            free = free or [g for g in grids if not held[g].is_finished()] or list(grids)
            study._storage.set_trial_system_attr(trial._trial_id, "search_space", self._search_space)
            study._storage.set_trial_system_attr(trial._trial_id, "grid_id", free[0])

    return OrderedGridSampler(space)


# ----------------------------------------------------------------------------- storage
def open_storage(url: str | None, study_dir: str, heartbeat: int, grace: int, max_retry: int):
    from optuna.storages import RDBStorage

    if url is None or url.endswith(".log"):
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

        path = url or os.path.join(study_dir, JOURNAL_NAME)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        lock = JournalFileOpenLock(path)
        if os.path.exists(path):
            lock.acquire()
            try:
                repair_journal(path)
            finally:
                lock.release()
        return JournalStorage(JournalFileBackend(path, lock_obj=lock))
    if "://" not in url:
        raise ValueError(f"--storage must be a journal file (*.log) or a database URL such as postgresql://..., got {url!r}")
    return RDBStorage(url, heartbeat_interval=heartbeat, grace_period=grace,
                      heartbeat_stale_trial_callback=_retry(max_retry), engine_kwargs={"pool_pre_ping": True})


def repair_journal(path: str) -> list[int]:
    """Drop the records of an Optuna journal file that cannot be read, before anyone appends.

    A write cut short (a kill, a full disk) leaves a last line without its newline: Optuna skips
    it on reading, but the next append lands on the same line and turns it into garbage, after
    which every read fails. Here a torn last line and any line that is not JSON are removed;
    the damaged file is kept beside it (``<path>.damaged-<ns>``) and a warning names the lines.
    Call it under the journal's lock. Returns the 1-based numbers of the dropped lines.
    """
    import warnings

    with open(path, "rb") as f:
        raw = f.read()
    lines = raw.split(b"\n")
    torn = lines.pop()  # b"" when the file ends with a newline
    bad = [i + 1 for i, line in enumerate(lines) if not _is_json(line)]
    if not torn and not bad:
        return []
    backup = f"{path}.damaged-{time.time_ns()}"
    shutil.copy2(path, backup)
    keep = [line for i, line in enumerate(lines) if i + 1 not in bad]
    dropped = bad + ([len(lines) + 1] if torn else [])
    atomic_write_bytes(path, b"".join(line + b"\n" for line in keep))
    warnings.warn(f"journal {path}: dropped {len(dropped)} unreadable record(s) at line(s) {dropped} "
                  f"({'a torn last line, ' if torn else ''}{len(bad)} not JSON); the damaged file is kept as {backup}",
                  RuntimeWarning, stacklevel=2)
    return dropped


def _is_json(line: bytes) -> bool:
    try:
        json.loads(line)
        return True
    except ValueError:
        return False


def _retry(max_retry: int):
    """Optuna's callback that queues a failed trial's parameters again (as a WAITING trial)."""
    import warnings

    from optuna.storages import RetryHeartbeatStaleTrialCallback

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "experimental": its interface is stable since Optuna 2.8
        return RetryHeartbeatStaleTrialCallback(max_retry=max_retry)


class FileHeartbeat:
    """The journal's stand-in for Optuna's RDB heartbeat: a file per running trial, touched
    every ``interval`` seconds by a thread, in ``<study-dir>/heartbeats/``."""

    def __init__(self, study_dir: str, trial_id: int, interval: int) -> None:
        self.path = os.path.join(study_dir, "heartbeats", str(trial_id))
        self.interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def _beat(self) -> None:
        while True:
            with open(self.path, "a"):
                os.utime(self.path)
            if self._stop.wait(self.interval):
                return

    def __enter__(self):
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.path)


def fail_stale_journal_trials(study, study_dir: str, grace: int, max_retry: int) -> list[int]:
    """Fail the running trials whose heartbeat file is older than ``grace`` seconds (or absent
    for longer than that since the trial started), and queue their grid points again."""
    from optuna.trial import TrialState

    failed = []
    now = time.time()
    retry = _retry(max_retry)
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        beat = os.path.join(study_dir, "heartbeats", str(t._trial_id))
        last = os.path.getmtime(beat) if os.path.exists(beat) else (t.datetime_start.timestamp() if t.datetime_start else now)
        if now - last <= grace:
            continue
        try:
            if not study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL):
                continue
        except Exception:  # another worker failed it first
            continue
        failed.append(t.number)
        retry(study, study._storage.get_trial(t._trial_id))
        with contextlib.suppress(FileNotFoundError):
            os.remove(beat)
    return failed


# ----------------------------------------------------------------------------- one trial
def _trial_config(config: dict, params: dict, run_dir: str) -> str:
    """The zoo config of one grid point: ours for algo/env, the arch and widths in the
    extractor, the study's budget, checkpoints in ``run_dir/checkpoint``."""
    from .zoo import config_section

    section = config_section(config["algo"], config["env"])
    section["policy_kwargs"] = repr(_policy_kwargs(section, config, params["arch"]))
    section["n_timesteps"] = config["n_timesteps"]
    section["env_kwargs"] = {**(section.get("env_kwargs") or {}), **config["env_kwargs"]}
    save_freq = max(config["n_timesteps"] // 4, 1)
    section["callback"] = [{"sb3_pointcloud.callbacks.ResumableCheckpoint": {
        "save_freq": save_freq, "name": config["env"], "save_path": os.path.join(run_dir, "checkpoint")}}]
    for k, v in params.items():
        if k not in ("arch", "seed"):
            section[k] = v
    path = os.path.join(run_dir, "config.yml")
    atomic_write(path, lambda f: yaml.safe_dump({config["env"]: section}, f, sort_keys=False))
    return path


def _read_curves(log_root: str) -> dict:
    """The training returns (Monitor) and masked evaluations of every run folder of a grid
    point (a resumed run continues in a new folder), in step order."""
    from .plots import ema

    steps, returns, evals = [], [], {}
    for folder in sorted(glob.glob(os.path.join(log_root, "*", "*_*"))):
        mon = os.path.join(folder, "0.monitor.csv")
        if os.path.exists(mon):
            import pandas as pd

            df = pd.read_csv(mon, skiprows=1)
            if len(df):
                steps.append(np.cumsum(df["l"].to_numpy()))
                returns.append(df["r"].to_numpy())
        npz = os.path.join(folder, "evaluations.npz")
        if os.path.exists(npz):
            d = np.load(npz)
            for t, r in zip(d["timesteps"], d["results"]):
                evals[int(t)] = float(np.mean(r))
    curve = {"eval_steps": sorted(evals), "eval_mean": [evals[t] for t in sorted(evals)]}
    if returns:
        # A resumed run's folder counts its episodes from 0: chain the folders (the steps a
        # killed run took after its last checkpoint count twice, a small overlap).
        chained, base = [], 0
        for s in steps:
            chained.append(s + base)
            base = int(chained[-1][-1])
        s, r = np.concatenate(chained), np.concatenate(returns)
        smooth = ema(r, 0.99)
        keep = np.unique(np.linspace(0, len(s) - 1, min(CURVE_POINTS, len(s))).astype(int))
        curve.update(train_steps=s[keep].astype(int).tolist(), train_return_ema99=np.round(smooth[keep], 3).tolist(),
                     train_episodes=int(len(r)))
    return curve


def _latest_checkpoint(run_dir: str, env_id: str) -> str | None:
    path = os.path.join(run_dir, "checkpoint", f"{env_id}.zip")
    return path if os.path.exists(path) else None


def _final_model(log_root: str, env_id: str) -> str:
    found = sorted(glob.glob(os.path.join(log_root, "*", "*_*", f"{env_id}.zip")), key=os.path.getmtime)
    if not found:
        raise RuntimeError(f"the training under {log_root} saved no {env_id}.zip")
    return found[-1]


def run_trial(config: dict, params: dict, study_dir: str, progress: bool = False) -> dict:
    """Train and evaluate one grid point; returns its results (also written to its folder)."""
    from .evaluation import load_agent, run_agent, summarize
    from .experiment import make_env, train
    from .model_files import model_env_options

    run_dir = os.path.join(study_dir, "runs", grid_key(params))
    log_root = os.path.join(run_dir, "logs")
    os.makedirs(run_dir, exist_ok=True)
    conf = _trial_config(config, params, run_dir)
    argv = ["--algo", config["algo"], "--env", config["env"], "--conf-file", conf, "-f", log_root,
            "--seed", str(params["seed"]), "--eval-freq", str(config["eval_freq"]),
            "--eval-episodes", str(config["eval_episodes"])]
    if config["hyperparams"]:
        argv += ["-params", *(f"{k}:{v}" for k, v in config["hyperparams"].items())]
    resume = _latest_checkpoint(run_dir, config["env"])
    if resume:
        argv += ["-i", resume]
    if progress:
        argv.append("--progress")
    import torch as th

    t0, cpu0 = time.time(), time.process_time()
    train(argv)
    train_s, train_cpu_s = time.time() - t0, time.process_time() - cpu0
    model_path = _final_model(log_root, config["env"])
    # The training env's options (sensor, scene), the protocol's length, the model's memory options.
    env_kwargs = {k: v for k, v in config["env_kwargs"].items() if k not in ("max_episode_steps", "time_horizon")}
    env_kwargs.update(model_env_options(model_path, config["protocol_steps"]))
    env = make_env(config["env"], env_kwargs, config["protocol_steps"])
    agent = load_agent(model_path, env, seed=0)
    run = run_agent(agent, env, config["protocol_episodes"], config["protocol_steps"], seed=0)
    env.close()
    pts = run["points"].astype(np.float64)
    summary = summarize(run)
    result = {
        "params": params, "model": os.path.relpath(model_path, study_dir), "train_seconds": round(train_s, 1),
        # Wall time includes any time the run was paused or shared the cores; CPU time (all
        # threads) and the thread count do not depend on what else ran.
        "train_cpu_seconds": round(train_cpu_s, 1), "torch_threads": th.get_num_threads(),
        "resumed_from": os.path.relpath(resume, study_dir) if resume else None,
        "final_points": summary["final_points"]["mean"], "auc": summary["auc"]["mean"],
        "finals": pts[:, -1].astype(int).tolist(), "aucs": np.round(pts[:, 1:].mean(axis=1), 3).tolist(),
        "curve": _read_curves(log_root),
    }
    atomic_write(os.path.join(run_dir, "result.json"), lambda f: json.dump(result, f))
    shutil.rmtree(os.path.join(run_dir, "checkpoint"), ignore_errors=True)  # the finished model stays
    for stale in glob.glob(os.path.join(run_dir, "checkpoint-*")):
        shutil.rmtree(stale, ignore_errors=True)
    return result


# ----------------------------------------------------------------------------- worker
def run_worker(args) -> int:
    """Create or join the study, then run grid points until the grid is done (or ``--n-trials``)."""
    import optuna
    try:
        check_worker_args(args)
        config = study_config(args)
        check_study_config(config)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    os.makedirs(args.study_dir, exist_ok=True)
    storage = open_storage(args.storage, args.study_dir, args.heartbeat, args.grace_period, args.max_retry)
    space = search_space(config)
    study = optuna.create_study(study_name=args.study_name, storage=storage, direction="maximize",
                                sampler=ordered_grid_sampler(space), load_if_exists=True)
    known = study.user_attrs.get("config")
    if known is None:
        study.set_user_attr("config", config)
    elif known != json.loads(json.dumps(config)):
        diff = sorted(k for k in config if json.loads(json.dumps(config[k])) != known.get(k))
        raise SystemExit(f"study {args.study_name!r} was created with other settings ({', '.join(diff)}): "
                         f"{ {k: known.get(k) for k in diff} }; use its settings or another --study-name")
    journal = not hasattr(storage, "record_heartbeat")
    if journal:
        failed = fail_stale_journal_trials(study, args.study_dir, args.grace_period, args.max_retry)
    else:  # Optuna does this at each trial's start; here first, so that a queued retry counts as work
        from optuna.storages import fail_stale_trials
        from optuna.trial import TrialState

        before = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))}
        fail_stale_trials(study)
        failed = sorted({t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))} - before)
    if failed:
        print(f"trials {failed} had no heartbeat for {args.grace_period} s: failed, their grid points queued again",
              flush=True)

    def objective(trial):
        params = {name: trial.suggest_categorical(name, values) for name, values in space.items()}
        taken = _holder(study, trial)
        if taken is not None:  # two workers raced for the last free point: leave it to the other
            raise optuna.TrialPruned(f"grid point {grid_key(params)} is already taken by trial {taken}")
        print(f"[study {args.study_name}] trial {trial.number}: {grid_key(params)}", flush=True)
        beat = FileHeartbeat(args.study_dir, trial._trial_id, args.heartbeat) if journal else contextlib.nullcontext()
        with beat:
            result = run_trial(config, params, args.study_dir, progress=args.progress)
        for key in ("final_points", "auc", "finals", "aucs", "curve", "train_seconds", "train_cpu_seconds",
                    "torch_threads", "model", "resumed_from"):
            trial.set_user_attr(key, result[key])
        return result["final_points"]

    n_grid = int(np.prod([len(v) for v in space.values()]))
    if _grid_done(study) == n_grid:
        print(f"study {args.study_name!r}: all {n_grid} grid points are done", flush=True)
        return 0
    ran = 0
    # One trial at a time, and only while a grid point is free (or a failed one is queued again):
    # GridSampler alone would start a second copy of a point another worker is running.
    while (args.n_trials is None or ran < args.n_trials) and _work_left(study, n_grid):
        study.optimize(objective, n_trials=1, catch=())
        ran += 1
    print(f"study {args.study_name!r}: {_grid_done(study)} of {n_grid} grid points done ({ran} trials in this worker)",
          flush=True)
    return 0


def _trials_by_grid(study, states) -> dict:
    out: dict = {}
    for t in study.get_trials(deepcopy=False, states=states):
        if "grid_id" in t.system_attrs:
            out.setdefault(t.system_attrs["grid_id"], []).append(t)
    return out


def _grid_done(study) -> int:
    from optuna.trial import TrialState

    return len(_trials_by_grid(study, (TrialState.COMPLETE,)))


def _work_left(study, n_grid: int) -> bool:
    """A queued (WAITING) trial, or a grid point that no trial has taken (complete, running, failed)."""
    from optuna.trial import TrialState

    if study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
        return True
    taken = _trials_by_grid(study, (TrialState.COMPLETE, TrialState.RUNNING, TrialState.FAIL, TrialState.PRUNED))
    return len(taken) < n_grid


def _holder(study, trial) -> int | None:
    """The number of another trial that holds this trial's grid point (running or complete)."""
    from optuna.trial import TrialState

    grid_id = study._storage.get_trial_system_attrs(trial._trial_id).get("grid_id")
    for t in _trials_by_grid(study, (TrialState.COMPLETE, TrialState.RUNNING)).get(grid_id, []):
        if t._trial_id != trial._trial_id:
            return t.number
    return None


def add_parser(sub) -> None:
    s = sub.add_parser("study", help="a grid of training runs (archs x seeds x factors) as one Optuna study",
                       description=__doc__.split("\n\n")[0])
    s.add_argument("--study-dir", required=True, help="the study's folder (journal, runs/, heartbeats/)")
    s.add_argument("--study-name", default="arch-study")
    s.add_argument("--storage", default=None, help="a journal file (*.log; default <study-dir>/journal.log) or a "
                                                     "database URL (postgresql://...)")
    s.add_argument("--algo", default="rainbow")
    s.add_argument("--env", default="SearchCoverage-v0")
    s.add_argument("--archs", nargs="+", required=True, help="arch strings, e.g. Cs256s128h1 Cs32h8")
    s.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    s.add_argument("--factor", action="append", help="another grid axis: a hyperparameter, name=v1,v2 (repeatable)")
    s.add_argument("--widths", default=None, help=f"JSON overriding the extractor widths {STUDY_WIDTHS}")
    s.add_argument("-params", "--hyperparams", nargs="+", default=None, help="key:value for every trial (the zoo's)")
    s.add_argument("--env-kwargs", nargs="+", default=None,
                   help="key:value added to the config's env_kwargs (training, evaluations and the protocol)")
    s.add_argument("-n", "--n-timesteps", type=int, default=20000, help="env steps per run")
    s.add_argument("--eval-freq", type=int, default=2000, help="masked evaluation every N env steps")
    s.add_argument("--eval-episodes", type=int, default=5)
    s.add_argument("--protocol-episodes", type=int, default=100)
    s.add_argument("--protocol-steps", type=int, default=100)
    s.add_argument("--n-trials", type=int, default=None, help="stop this worker after N trials (default: the grid)")
    s.add_argument("--heartbeat", type=int, default=60, help="seconds between a running trial's heartbeats")
    s.add_argument("--grace-period", type=int, default=300, help="a trial silent this long is failed and rerun")
    s.add_argument("--max-retry", type=int, default=3, help="reruns of one grid point after failures")
    s.add_argument("--progress", action="store_true", help="a progress bar per training run")
    s.set_defaults(func=run_worker)

