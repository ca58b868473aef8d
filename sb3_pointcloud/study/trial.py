"""One grid point: its zoo config, the training run (resumed from its checkpoint), the protocol."""

from __future__ import annotations

import glob
import json
import os
import shutil
import time

import numpy as np
import yaml

from ..io import atomic_write
from .sampler import grid_key
from .settings import _policy_kwargs

CURVE_POINTS = 200  # the training-return curve is kept at most this many points per trial


def _trial_config(config: dict, params: dict, run_dir: str) -> str:
    """The zoo config of one grid point: ours for algo/env, the arch and widths in the
    extractor, the study's budget, checkpoints in ``run_dir/checkpoint``."""
    from ..zoo import config_section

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
    from ..plots import ema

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


def zoo_values(hyperparams: dict[str, str]) -> dict:
    """The study's ``-params`` text (stored as written) as the values the zoo's ``-params`` gives:
    each evaluated as Python, as rl_zoo3 evaluates it."""
    return {k: eval(v) if isinstance(v, str) else v for k, v in hyperparams.items()}  # noqa: S307 - as the zoo


def run_trial(config: dict, params: dict, study_dir: str, progress: bool = False) -> dict:
    """Train and evaluate one grid point; returns its results (also written to its folder)."""
    from ..evaluation import load_agent, run_agent, summarize
    from ..experiment import TrainConfig, make_env, train
    from ..model_files import EPISODE_KEYS, play_env_kwargs

    run_dir = os.path.join(study_dir, "runs", grid_key(params))
    log_root = os.path.join(run_dir, "logs")
    os.makedirs(run_dir, exist_ok=True)
    conf = _trial_config(config, params, run_dir)
    resume = _latest_checkpoint(run_dir, config["env"])
    run = TrainConfig(algo=config["algo"], env=config["env"], conf_file=conf, log_folder=log_root,
                      seed=int(params["seed"]), eval_freq=int(config["eval_freq"]),
                      eval_episodes=int(config["eval_episodes"]), hyperparams=zoo_values(config["hyperparams"]),
                      trained_agent=resume or "", progress=progress)
    import torch as th

    t0, cpu0 = time.time(), time.process_time()
    train(run)
    train_s, train_cpu_s = time.time() - t0, time.process_time() - cpu0
    model_path = _final_model(log_root, config["env"])
    # The training env's options (sensor, scene), the protocol's length, the model's memory options.
    env_kwargs = play_env_kwargs(config["env_kwargs"], model_path, config["protocol_steps"], drop=EPISODE_KEYS)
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
