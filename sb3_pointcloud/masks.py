"""The action-mask convention, in one place. It is sb3-contrib's: the env has
``action_masks() -> (A,) bool`` (True = legal), a VecEnv gives ``(n_envs, A)`` through
``env_method``, and an agent takes them as ``predict(..., action_masks=...)``. Every reader in
the package goes through here: :func:`env_masks` to read them, :func:`supports_masks` to ask
whether an agent takes them, :func:`validate_masks` to check what a caller passed. The info key
that carries a step's mask across a VecEnv's auto-reset is
:data:`search_coverage_envs.contract.ACTION_MASK_KEY`.
"""

from __future__ import annotations

import inspect

import numpy as np
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from stable_baselines3.common.vec_env import VecEnv

MASKS_METHOD = "action_masks"  # sb3-contrib's method name on the env, and predict's keyword

__all__ = ["MASKS_METHOD", "env_masks", "is_masking_supported", "supports_masks", "validate_masks"]


def env_masks(env) -> np.ndarray:
    """The legal actions now: (n_envs, A) for a VecEnv (sb3-contrib's ``get_action_masks``), (A,) for
    a gymnasium env, through its wrappers. AttributeError where the env has no ``action_masks()``;
    ValueError where what it returns is not a mask (checked as returned, before any cast: NaN or
    0.5 is refused, not read as legal)."""
    if isinstance(env, VecEnv):
        raw = np.asarray(get_action_masks(env))
        return validate_masks(raw, _n_actions(env, raw), env.num_envs, source="the env's action_masks()")
    raw = np.asarray(env.get_wrapper_attr(MASKS_METHOD)())
    return validate_masks(raw, _n_actions(env, raw), source="the env's action_masks()")[0]


def _n_actions(env, raw: np.ndarray) -> int:
    n = getattr(env.action_space, "n", None)  # Discrete; otherwise the mask's own width
    return int(n) if n is not None else int(raw.shape[-1]) if raw.ndim else 0


def supports_masks(agent) -> bool:
    """Whether ``agent.predict`` takes ``action_masks=``.

    Our algorithms, baselines' wrappers and evaluation wrappers say so with the class attribute
    ``accepts_action_masks``; sb3-contrib's ``MaskablePPO`` does by its type. Any other agent (a
    user's own) is asked by the signature of its ``predict``, as sb3-contrib's own agents look.
    """
    declared = getattr(type(agent), "accepts_action_masks", None)
    if declared is not None:
        return bool(declared)
    from sb3_contrib import MaskablePPO

    if isinstance(agent, MaskablePPO):
        return True
    try:
        return MASKS_METHOD in inspect.signature(agent.predict).parameters
    except (AttributeError, TypeError, ValueError):
        return False


def validate_masks(action_masks, n_actions: int, n_rows: int | None = None, source: str = "action_masks") -> np.ndarray:
    """Action masks as a (rows, A) bool array, or a ValueError naming what is wrong.

    Accepted: shape (A,) or (rows, A); booleans, or numbers that are all 0 or 1; at least one
    legal action per row. ``n_rows``, when given, is the number of observations.
    """
    arr = np.asarray(action_masks)
    if arr.dtype == object or not (arr.dtype == bool or np.issubdtype(arr.dtype, np.number)):
        raise ValueError(f"{source} must be booleans or 0/1 numbers, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != n_actions or (n_rows is not None and arr.shape[0] != n_rows):
        want = f"({n_actions},) or ({n_rows if n_rows is not None else 'n_envs'}, {n_actions})"
        raise ValueError(f"{source} must have shape {want}, got {np.asarray(action_masks).shape}")
    if arr.dtype != bool:
        if not np.isin(arr, (0, 1)).all():
            bad = arr[~np.isin(arr, (0, 1))].ravel()[:3].tolist()
            raise ValueError(f"{source} must be booleans or 0/1 (True = legal), got values such as {bad}; "
                             "an index list of legal actions is not a mask")
        arr = arr.astype(bool)
    empty = np.flatnonzero(~arr.any(axis=1))
    if len(empty):
        raise ValueError(f"{source} row {int(empty[0])} allows no action: at least one must be legal")
    return arr
