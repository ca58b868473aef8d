"""The statistics of every report, one copy each: Student-t intervals, rliable's IQM and
probability of improvement with stratified-bootstrap CIs.

rliable bootstraps with numpy's global generator; every function here seeds it locally
(``seed``) and puts the caller's state back, so a report is reproducible and leaves the rest
of the program's randomness alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np

T = TypeVar("T")


def seeded(fn: Callable[[], T], seed: int = 0) -> T:
    """``fn()`` with numpy's global generator seeded, then restored to the caller's state."""
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        return fn()
    finally:
        np.random.set_state(state)


def _scores(name: str, x) -> np.ndarray:
    """``x`` as float64, refused where it holds no score at all (a report of nothing)."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.size == 0:
        raise ValueError(f"{name} needs at least one score, got an empty array of shape {arr.shape}")
    return arr


def t_interval(x, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and half-width of the 95 % Student-t interval along ``axis`` (width 0 from one sample)."""
    from scipy import stats

    x = _scores("t_interval", x)
    n = x.shape[axis]
    mean = x.mean(axis=axis)
    if n < 2:
        return mean, np.zeros_like(mean)
    return mean, x.std(axis=axis, ddof=1) / math.sqrt(n) * stats.t.ppf(0.975, n - 1)


def iqm(scores, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """rliable's interquartile mean and its 95 % stratified-bootstrap CI: (point, low, high).

    ``scores``: (runs, tasks), or a 1-D array of single scores (one task).
    """
    from rliable import library as rly
    from rliable import metrics

    x = _scores("iqm", scores)
    x = x.reshape(-1, 1) if x.ndim == 1 else x
    point, ci = seeded(lambda: rly.get_interval_estimates({"a": x}, lambda s: np.array([metrics.aggregate_iqm(s)]),
                                                          reps=reps), seed)
    return float(point["a"][0]), float(ci["a"][0, 0]), float(ci["a"][1, 0])


def improvement_probability(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement``, vectorised: per task, the Mann-Whitney U
    of runs x over runs y divided by n_x n_y (P(X > Y) + P(X = Y) / 2), averaged over tasks.
    rliable calls scipy's ``mannwhitneyu`` once per task and bootstrap draw: 30 tasks x 2000
    draws took minutes a comparison, this takes milliseconds. (runs_x, tasks), (runs_y, tasks)."""
    greater = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float((greater + 0.5 * ties).mean())


def probability_of_improvement(x, y, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """rliable's P(X > Y) of runs ``x`` (runs, tasks) over ``y`` (runs, tasks), with its 95 % CI
    (rliable's stratified bootstrap of :func:`improvement_probability`)."""
    from rliable import library as rly

    x, y = _scores("probability_of_improvement (x)", x), _scores("probability_of_improvement (y)", y)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"probability_of_improvement needs x and y as (runs, tasks) with the same tasks, got "
                         f"{x.shape} and {y.shape}")
    point, ci = seeded(lambda: rly.get_interval_estimates({"x,y": (x, y)}, improvement_probability, reps=reps), seed)
    return float(point["x,y"]), float(np.ravel(ci["x,y"])[0]), float(np.ravel(ci["x,y"])[1])
