"""The paper's evaluation protocol: N episodes x T steps per agent, on the same layouts.

Episode ``e`` of every agent starts from ``env.reset(seed=seed + e)``, so all agents see the
same layouts and start poses. Each step records |T| + |F| (the points that the reward
counts). An episode that ends early (a collision on the bare env) keeps its last value for
the remaining steps, and the collision is counted.

Outputs (see :func:`write_results`):

- ``episodes.csv``, long format: ``agent, episode, seed, step, points, targets, floor``;
- ``summary.json``, per agent: the mean and 95 % CI (Student t) of the points at each step,
  the best and worst trajectories (by final points), the final points (mean, CI, and the IQM
  with a stratified-bootstrap 95 % CI from rliable), the area under the points-versus-step
  curve (the mean points over steps 1..T), the time to first target and the collisions;
- ``comparison.png``: the paper's baseline figure (see :mod:`.plots`).
"""

from __future__ import annotations

import csv
import json
import os
from typing import Any

import gymnasium as gym
import numpy as np

from search_coverage_envs.contract import ObsLayout

from .io import atomic_write
from .masks import env_masks, supports_masks
from .stats import iqm, t_interval

CSV_FIELDS = ("agent", "episode", "seed", "step", "points", "targets", "floor")


def _points(info: dict) -> tuple[int, int, int]:
    t, f = int(info["targets_found"]), int(info["floor_found"])
    return t + f, t, f


def record_episode(agent, env: gym.Env, steps: int, seed: int, render: bool = False) -> tuple[list[dict], dict]:
    """One episode on layout ``reset(seed=seed)``, masked and deterministic as the protocol plays.

    :return: one frame per step (``obs``, ``pose``, ``grid_shape``, ``layout`` (the observation's
        :class:`~search_coverage_envs.contract.ObsLayout`), ``points`` so far, and the ``image`` of
        ``env.render()`` with ``render``), and the last info
    """
    obs, info = env.reset(seed=seed)
    if hasattr(agent, "reset"):
        agent.reset()
    grid = env.get_wrapper_attr("grid_shape")
    layout = ObsLayout.of_space(env.observation_space)

    def frame(o, i):
        out = {"obs": o, "pose": env.get_wrapper_attr("pose"), "grid_shape": grid, "layout": layout,
               "points": _points(i)[0]}
        if render:
            out["image"] = env.render()
        return out

    frames = [frame(obs, info)]
    takes_masks = supports_masks(agent)
    for _ in range(steps):
        kw = {"action_masks": env_masks(env)} if takes_masks else {}
        action, _ = agent.predict(obs, deterministic=True, **kw)
        obs, _, term, trunc, info = env.step(int(np.asarray(action).reshape(())))
        frames.append(frame(obs, info))
        if term or trunc:
            break
    return frames, info


def run_agent(agent, env: gym.Env, episodes: int, steps: int, seed: int = 0, progress=None) -> dict[str, np.ndarray]:
    """Roll ``agent`` (anything with SB3's ``predict``) for the protocol.

    Masked models get the env's masks (``predict(..., action_masks=...)``) when they accept them.

    :return: ``points``, ``targets``, ``floor`` (episodes, steps + 1) int arrays,
        ``first_target`` (episodes,) (-1: never), ``collisions`` (episodes,)
    """
    shape = (episodes, steps + 1)
    out = {k: np.zeros(shape, dtype=np.int64) for k in ("points", "targets", "floor")}
    first = np.full(episodes, -1, dtype=np.int64)
    collisions = np.zeros(episodes, dtype=np.int64)
    takes_masks = supports_masks(agent)
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        if hasattr(agent, "reset"):
            agent.reset()
        row = [_points(info)]
        if info["targets_found"] > 0:
            first[e] = 0
        for t in range(1, steps + 1):
            kw = {"action_masks": env_masks(env)} if takes_masks else {}
            action, _ = agent.predict(obs, deterministic=True, **kw)
            obs, _, terminated, truncated, info = env.step(int(np.asarray(action).reshape(())))
            row.append(_points(info))
            if first[e] < 0 and info["targets_found"] > 0:
                first[e] = t
            if info.get("collided"):
                collisions[e] += 1
            if progress is not None:
                progress.update(1)
            if terminated or truncated:
                if progress is not None:
                    progress.update(steps - t)
                break
        row += [row[-1]] * (steps + 1 - len(row))
        arr = np.array(row)
        out["points"][e], out["targets"][e], out["floor"][e] = arr[:, 0], arr[:, 1], arr[:, 2]
    out["first_target"], out["collisions"] = first, collisions
    return out


class EpsilonGreedy:
    """Evaluation-time epsilon-greedy around an agent, the DQN papers' protocol (epsilon = 0.05).

    With probability ``epsilon`` the step takes a uniformly random legal action (from the masks;
    any action when none are given), otherwise the agent's own. A deterministic, memoryless
    policy that comes back to an identical observation (nothing new seen since it was last
    there) repeats the same cycle until the episode ends; the random steps break such cycles.
    One generator, seeded once, so an evaluation is reproducible.

    :param agent: the agent to wrap (SB3's ``predict``)
    :param epsilon: the share of steps that take a random legal action
    :param n_actions: the action space's size
    :param seed: the generator's seed
    """

    accepts_action_masks = True

    def __init__(self, agent, epsilon: float, n_actions: int, seed: int = 0):
        if not 0.0 <= float(epsilon) <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
        self.agent, self.epsilon, self.n_actions = agent, float(epsilon), int(n_actions)
        self.rng = np.random.default_rng(seed)
        self._inner_masks = supports_masks(agent)

    def reset(self) -> None:
        if hasattr(self.agent, "reset"):
            self.agent.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True, action_masks=None):
        if self.rng.random() < self.epsilon:
            legal = np.arange(self.n_actions) if action_masks is None else np.flatnonzero(np.asarray(action_masks))
            return np.int64(self.rng.choice(legal)), state
        kw = {"action_masks": action_masks} if self._inner_masks and action_masks is not None else {}
        return self.agent.predict(observation, state, episode_start, deterministic, **kw)


class LoopBreaker:
    """Episode memory that keeps a deterministic masked agent out of cycles.

    The env is deterministic and the observation is the whole state the agent sees (its pose
    and the cloud so far), so an agent that takes the same action at an observation it has
    already been at repeats the same cycle to the end of the episode. This wrapper counts, per
    episode, the actions taken at each observation (keyed by its bytes) and hands the agent the
    masks of the legal actions tried least often there: the first visit is the agent's own
    choice, a repeat gets its best untried action, and so on. No randomness; needs an agent
    that takes ``action_masks``.

    :param agent: the agent to wrap (SB3's ``predict``)
    :param n_actions: the action space's size
    """

    accepts_action_masks = True

    def __init__(self, agent, n_actions: int):
        if not supports_masks(agent):
            raise ValueError(f"LoopBreaker needs an agent whose predict takes action_masks, got {type(agent).__name__}")
        self.agent, self.n_actions = agent, int(n_actions)
        self.tries: dict[bytes, np.ndarray] = {}
        self.repeats = 0  # steps at an observation already seen in this episode

    def reset(self) -> None:
        self.tries.clear()
        self.repeats = 0
        if hasattr(self.agent, "reset"):
            self.agent.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True, action_masks=None):
        legal = np.ones(self.n_actions, bool) if action_masks is None else np.asarray(action_masks, bool)
        key = np.ascontiguousarray(observation).tobytes()
        counts = self.tries.setdefault(key, np.zeros(self.n_actions, np.int64))
        if counts.any():
            self.repeats += 1
        least = legal & (counts == counts[legal].min()) if legal.any() else legal
        action, state = self.agent.predict(observation, state, episode_start, deterministic, action_masks=least)
        counts[int(np.asarray(action).reshape(()))] += 1
        return action, state


class GainFirst:
    """A test-time rule on a model with a gain head: the best predicted gain first, Q after.

    At each step the model's gain head predicts the points each legal action would bring
    (``predict_gains``, from the observation alone). While the best of them reaches
    ``threshold`` points the step takes that action; once no action is predicted to reveal that
    much, the agent's own masked Q-argmax decides. Deterministic; ``gain_steps`` counts the
    steps the gain head decided. With ``threshold`` above anything the head predicts it is
    the plain agent.

    :param agent: a model with a gain head (Rainbow with ``aux_gain_coef`` > 0)
    :param threshold: points: the head's best prediction must reach it to be taken
    :param n_actions: the action space's size
    """

    accepts_action_masks = True

    def __init__(self, agent, threshold: float, n_actions: int):
        if not getattr(agent, "has_gain_head", False):
            raise ValueError(f"the gain-first rule needs a model with a gain head (Rainbow trained with "
                             f"aux_gain_coef > 0), got {type(agent).__name__}")
        if isinstance(threshold, bool) or not np.isfinite(threshold) or threshold < 0:
            raise ValueError(f"threshold must be a finite number of points >= 0, got {threshold!r}")
        self.agent, self.threshold, self.n_actions = agent, float(threshold), int(n_actions)
        self.gain_steps = self.steps = 0

    def reset(self) -> None:
        if hasattr(self.agent, "reset"):
            self.agent.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True, action_masks=None):
        legal = np.ones(self.n_actions, bool) if action_masks is None else np.asarray(action_masks, bool).reshape(-1)
        gains = np.where(legal, self.agent.predict_gains(observation)[0], -np.inf)
        self.steps += 1
        if legal.any() and gains.max() >= self.threshold:
            self.gain_steps += 1
            return np.int64(gains.argmax()), state
        return self.agent.predict(observation, state, episode_start, deterministic, action_masks=legal)


def iqm_ci(finals: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """rliable's IQM of the final points, with a stratified-bootstrap 95 % CI (:func:`stats.iqm`)."""
    return iqm(np.asarray(finals).reshape(-1), reps=reps, seed=seed)


def summarize(run: dict[str, np.ndarray]) -> dict[str, Any]:
    pts = run["points"].astype(np.float64)
    mean, half = t_interval(pts)
    finals = pts[:, -1]
    f_mean, f_half = t_interval(finals)
    best, worst = int(np.argmax(finals)), int(np.argmin(finals))
    auc = pts[:, 1:].mean(axis=1)
    a_mean, a_half = t_interval(auc)
    iqm, iqm_lo, iqm_hi = iqm_ci(finals)
    ft = run["first_target"]
    found = ft >= 0
    return {
        "episodes": int(pts.shape[0]),
        "steps": int(pts.shape[1] - 1),
        "mean": mean.round(3).tolist(),
        "ci95_low": (mean - half).round(3).tolist(),
        "ci95_high": (mean + half).round(3).tolist(),
        "best": {"episode": best, "points": pts[best].astype(int).tolist()},
        "worst": {"episode": worst, "points": pts[worst].astype(int).tolist()},
        "final_points": {"mean": round(float(f_mean), 2), "ci95": round(float(f_half), 2),
                         "iqm": round(iqm, 2), "iqm_ci95": [round(iqm_lo, 2), round(iqm_hi, 2)],
                         "min": int(finals.min()), "max": int(finals.max())},
        "auc": {"mean": round(float(a_mean), 2), "ci95": round(float(a_half), 2)},
        "time_to_first_target": {"mean": round(float(ft[found].mean()), 2) if found.any() else None,
                                 "median": float(np.median(ft[found])) if found.any() else None,
                                 "never_found": int((~found).sum())},
        "collisions": int(run["collisions"].sum()),
    }


def write_results(runs: dict[str, dict[str, np.ndarray]], out: str, seed: int, meta: dict | None = None) -> dict:
    """episodes.csv, summary.json and comparison.png in ``out``; returns the summary."""
    def csv_rows(f):
        w = csv.writer(f)
        w.writerow(CSV_FIELDS)
        for agent, run in runs.items():
            n_ep, n_t = run["points"].shape
            for e in range(n_ep):
                for t in range(n_t):
                    w.writerow((agent, e, seed + e, t, run["points"][e, t], run["targets"][e, t], run["floor"][e, t]))

    atomic_write(os.path.join(out, "episodes.csv"), csv_rows)
    summary = {"meta": {**(meta or {}), "seed": seed}, "agents": {a: summarize(r) for a, r in runs.items()}}
    atomic_write(os.path.join(out, "summary.json"), lambda f: json.dump(summary, f, indent=1))
    from .plots import plot_comparison

    plot_comparison(summary, os.path.join(out, "comparison.png"))
    return summary


def load_agent(spec: str, env: gym.Env, seed: int = 0):
    """A baseline name (:data:`baselines.BASELINES`, e.g. greedy or lookahead-2) or a model .zip."""
    from .baselines import make_baseline

    if spec.endswith(".zip") or os.path.exists(spec):
        model = load_model(spec)
        check_model_fits(model, env, spec)
        return model
    return make_baseline(spec, env, seed=seed)


def load_model(path: str):
    """Load a saved model with the algorithm its policy class belongs to (for inference)."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from .algorithms import algorithm_for_policy
    from .model_files import saved_data

    saved_data(path)  # a clear error for a missing file or one that is not an SB3 zip, before unpickling
    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    cls = algorithm_for_policy(data.get("policy_class"))
    return cls.load(path, buffer_size=1, device="cpu")


def check_model_fits(model, env, spec: str) -> None:
    """A clear error where a model's observation space is not the env's."""
    ours, theirs = env.observation_space, getattr(model, "observation_space", None)
    if theirs is not None and getattr(theirs, "shape", None) != ours.shape:
        raise ValueError(
            f"the model expects observations of shape {theirs.shape}, the env gives {ours.shape}: "
            "build the env with the options the model was trained with (--env-kwargs trail:True / "
            "time_feature:True time_horizon:N), or leave them out so they are read from the model"
        )


def agent_label(spec: str, depth: int = 2) -> str:
    """A baseline's name, or a model's path without ``.zip``, its last ``depth`` parts."""
    if not spec.endswith(".zip"):
        return spec
    parts = os.path.abspath(spec)[:-4].split(os.sep)
    return "/".join(parts[-depth:])


def agent_labels(specs: list[str]) -> list[str]:
    """Distinct labels: model paths get as many trailing parts as it takes to tell them apart
    (two runs both called ``SearchCoverage-v0_1`` in different folders); a repeated spec is refused."""
    dup = [s for s in specs if specs.count(s) > 1]
    if dup:
        raise ValueError(f"agent {dup[0]!r} is given twice")
    for depth in range(2, 64):
        labels = [agent_label(s, depth) for s in specs]
        if len(set(labels)) == len(labels):
            return labels
    return list(specs)
