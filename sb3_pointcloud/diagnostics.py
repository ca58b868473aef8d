"""Does an agent read the cloud? Issue 23's measurements of early play, made reproducible.

:func:`play_with_gains` plays an agent as the protocol does (masked, deterministic) and, before
each step, asks the env's ``peek`` what every legal action would bring: the one-step gains the
agent could have read from its observation. ``peek`` is the simulator's, for this diagnosis
only; the agent never sees it, and peeking changes nothing (the step reuses the peeked scan).
:func:`reading_stats` sums that up over the first steps:

- ``first_action``: how often each action opens an episode;
- ``action_share``: each action's share of the moves;
- ``best_share``: the share of steps, among those where some legal action gains anything, on
  which the agent took an action that gains the most;
- ``lost_per_step`` / ``offered_per_step``: the mean of (most gain - gain taken) and of the most
  gain on offer, in points per step;
- ``q_gain_corr``: within a state, the Pearson correlation of the agent's expected Q-values with
  the gains over the legal actions, averaged over states where both vary (models only);
- ``head_best_share`` / ``head_gain_corr`` (models with a gain head only): the same two readings
  of the gain head's predictions, in the states the agent's own play reached: the share of
  states with some gain where the head's legal argmax gains the most, and its within-state
  correlation with the gains.

    record = play_with_gains(load_agent(path, env), env, episodes=20, steps=100, seed=1000)
    reading_stats(record, tuple(a.name for a in Action))
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .masks import env_masks, supports_masks


def model_q_values(model) -> Callable[[np.ndarray], np.ndarray] | None:
    """``obs -> (A,)`` expected Q of one of our DQN-family models, or None for anything else."""
    q_net = getattr(model, "q_net", None)
    if q_net is None or not hasattr(model, "policy"):
        return None
    import torch as th

    def q_values(obs: np.ndarray) -> np.ndarray:
        model.policy.set_training_mode(False)
        obs_t, _ = model.policy.obs_to_tensor(obs)
        with th.inference_mode():
            return q_net(obs_t).float().cpu().numpy().reshape(-1)

    return q_values


def model_gain_predictions(model) -> Callable[[np.ndarray], np.ndarray] | None:
    """``obs -> (A,)`` the gain head's predicted points of a model that has one, else None."""
    if not getattr(model, "has_gain_head", False):
        return None
    return lambda obs: np.asarray(model.predict_gains(obs), dtype=np.float64).reshape(-1)


def play_with_gains(agent, env, episodes: int, steps: int, seed: int = 0,
                    q_values: Callable[[np.ndarray], np.ndarray] | None = None,
                    head_gains: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Play ``episodes`` layouts (``reset(seed=seed + e)``) for ``steps`` steps, recording before
    each step the gain of every action (the env's ``peek``; NaN where illegal).

    :param q_values: ``obs -> (A,)`` the agent's values to record beside (:func:`model_q_values`)
    :param head_gains: ``obs -> (A,)`` the gain head's predictions to record beside
        (:func:`model_gain_predictions`)
    :return: ``gains`` (E, T, A) float, ``actions`` (E, T) int, ``rewards`` (E, T) float, ``q``
        and ``head`` (E, T, A) float (NaN without ``q_values`` / ``head_gains``); a step after the
        episode ended is -1 / NaN
    """
    for name, value in (("episodes", episodes), ("steps", steps)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    n_actions = int(env.action_space.n)
    peek = env.get_wrapper_attr("peek")
    gains = np.full((episodes, steps, n_actions), np.nan)
    q = np.full((episodes, steps, n_actions), np.nan)
    head = np.full((episodes, steps, n_actions), np.nan)
    rewards = np.full((episodes, steps), np.nan)
    actions = np.full((episodes, steps), -1, dtype=np.int64)
    takes_masks = supports_masks(agent)
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        if hasattr(agent, "reset"):
            agent.reset()
        for t in range(steps):
            legal = env_masks(env)
            gains[e, t] = [peek(a) if legal[a] else np.nan for a in range(n_actions)]
            if q_values is not None:
                q[e, t] = q_values(obs)
            if head_gains is not None:
                head[e, t] = head_gains(obs)
            kw = {"action_masks": legal} if takes_masks else {}
            action, _ = agent.predict(obs, deterministic=True, **kw)
            actions[e, t] = int(np.asarray(action).reshape(()))
            obs, rewards[e, t], terminated, truncated, _ = env.step(actions[e, t])
            if terminated or truncated:
                break
    return {"gains": gains, "actions": actions, "rewards": rewards, "q": q, "head": head}


def _within_state_corr(q: np.ndarray, g: np.ndarray) -> float:
    """Pearson correlation of q and g over the legal (non-NaN) actions; NaN where either is constant."""
    legal = ~np.isnan(g) & ~np.isnan(q)
    if legal.sum() < 2:
        return np.nan
    a, b = q[legal] - q[legal].mean(), g[legal] - g[legal].mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else np.nan


def reading_stats(record: dict[str, np.ndarray], action_names: tuple[str, ...]) -> dict:
    """The summary of :func:`play_with_gains`'s record (see the module's docstring)."""
    gains, actions, q = record["gains"], record["actions"], record["q"]
    if len(action_names) != gains.shape[-1]:
        raise ValueError(f"action_names has {len(action_names)} names for {gains.shape[-1]} actions")
    played = actions >= 0
    acts = actions[played]
    g = gains[played]  # (n, A)
    best = np.nanmax(g, axis=1)
    taken = g[np.arange(len(acts)), acts]
    some_gain = best > 0
    firsts = actions[:, 0][actions[:, 0] >= 0]
    corr = np.array([_within_state_corr(qi, gi) for qi, gi in zip(q[played], g)])
    out = {
        "steps": int(played.sum()),
        "first_action": {n: int((firsts == a).sum()) for a, n in enumerate(action_names)},
        "action_share": {n: float((acts == a).mean()) for a, n in enumerate(action_names)},
        "best_share": float((taken[some_gain] >= best[some_gain]).mean()) if some_gain.any() else float("nan"),
        "lost_per_step": float((best - taken).mean()),
        "offered_per_step": float(best.mean()),
        "q_gain_corr": float(np.nanmean(corr)) if np.isfinite(corr).any() else float("nan"),
        "q_gain_corr_states": int(np.isfinite(corr).sum()),
    }
    head = record.get("head")
    if head is not None and not np.isnan(head[played]).all():
        h = np.where(np.isnan(g), -np.inf, head[played])  # the head's legal argmax
        pick = g[np.arange(len(acts)), h.argmax(axis=1)]
        out["head_best_share"] = float((pick[some_gain] >= best[some_gain]).mean()) if some_gain.any() else float("nan")
        head_corr = np.array([_within_state_corr(hi, gi) for hi, gi in zip(head[played], g)])
        out["head_gain_corr"] = float(np.nanmean(head_corr)) if np.isfinite(head_corr).any() else float("nan")
    return out
