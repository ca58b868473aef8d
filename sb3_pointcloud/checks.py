"""Values checked once, at the door: each constructor argument of the algorithms and the replay
buffer is a real number in its range (finite), a whole number where it counts, or a real boolean
(``'no'`` is not False). Errors name the argument and the value."""

from __future__ import annotations

import math
from numbers import Integral, Real


def check_bool(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return value


def check_number(name: str, value, low: float | None = None, high: float | None = None, *, integer: bool = False,
                 low_open: bool = False, allow_none: bool = False):
    """``value`` if it is a finite number in [low, high] (``low_open``: (low, high]), else ValueError."""
    if value is None and allow_none:
        return value
    kind = Integral if integer else Real
    if isinstance(value, bool) or not isinstance(value, kind) or not math.isfinite(value):
        what = "a whole number" if integer else "a finite number"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be <= {high}, got {value!r}")
    return value


def check_algorithm_kwargs(kwargs: dict) -> None:
    """SB3's off-policy arguments as our algorithms receive them (only those given are checked)."""
    ranges = {
        "buffer_size": (1, None, True), "batch_size": (1, None, True), "learning_starts": (0, None, True),
        "target_update_interval": (1, None, True), "exploration_fraction": (0.0, 1.0, False),
        "exploration_initial_eps": (0.0, 1.0, False), "exploration_final_eps": (0.0, 1.0, False),
        "max_grad_norm": (0.0, None, False), "tau": (0.0, 1.0, False), "gamma": (0.0, 1.0, False),
    }
    for name, (low, high, integer) in ranges.items():
        if name in kwargs:
            check_number(name, kwargs[name], low, high, integer=integer, low_open=name in ("max_grad_norm", "tau"))
    if kwargs.get("seed") is not None:
        check_number("seed", kwargs["seed"], 0, integer=True)
    if "verbose" in kwargs:
        check_number("verbose", kwargs["verbose"], 0, 2, integer=True)
    lr = kwargs.get("learning_rate")
    if lr is not None and not callable(lr):
        check_number("learning_rate", lr, 0.0, low_open=True)
    steps = kwargs.get("gradient_steps")
    if steps is not None and steps != -1:
        check_number("gradient_steps", steps, 1, integer=True)
    freq = kwargs.get("train_freq")
    if freq is not None:
        n = freq[0] if isinstance(freq, tuple) and len(freq) == 2 else freq
        check_number("train_freq", n, 1, integer=True)


def check_choice(name: str, value, choices):
    """``value`` if it is one of ``choices``, else ValueError naming them."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value
