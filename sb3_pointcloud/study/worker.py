"""The worker: create or join the study, take free grid points until the grid is done; the CLI parser."""

from __future__ import annotations

import contextlib
import json
import os

import numpy as np

from .sampler import grid_key, ordered_grid_sampler, search_space
from .settings import STUDY_WIDTHS, check_study_config, check_worker_args, study_config
from .storage import FileHeartbeat, fail_stale_journal_trials, open_storage
from .trial import run_trial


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
    """The number of another trial that holds this trial's grid point: a complete one, or a
    running one with a lower number. Two workers whose samplers read the storage at the same
    moment can both take the same free point; the earlier trial keeps it and the later one
    yields, so that exactly one of them runs it (were each to yield to the other, both would be
    pruned and the point never run)."""
    from optuna.trial import TrialState

    grid_id = study._storage.get_trial_system_attrs(trial._trial_id).get("grid_id")
    for t in _trials_by_grid(study, (TrialState.COMPLETE, TrialState.RUNNING)).get(grid_id, []):
        if t._trial_id != trial._trial_id and (t.state == TrialState.COMPLETE or t.number < trial.number):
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
