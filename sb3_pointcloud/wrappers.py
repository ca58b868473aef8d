"""CollisionFreeWrapper: action masks in sb3-contrib's convention, and no illegal execution."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .masks import MASKS_METHOD, env_masks


class IllegalActionError(ValueError):
    """An illegal action reached an env wrapped to refuse it."""


class CollisionFreeWrapper(gym.Wrapper):
    """Expose ``action_masks()`` and refuse to execute an illegal action.

    :param on_illegal: ``"raise"`` (default): an illegal action raises
        :class:`IllegalActionError`, so a bug that lets one through is loud. ``"collide"``:
        pass it on to the env, which ends the episode with its collision reward; for evaluating
        a model whose ``predict`` is called without masks (the zoo's EvalCallback, ``enjoy``),
        so a collision is counted, not a crash.
    """

    def __init__(self, env: gym.Env, on_illegal: str = "raise") -> None:
        super().__init__(env)
        if on_illegal not in ("raise", "collide"):
            raise ValueError(f"on_illegal must be 'raise' or 'collide', got {on_illegal!r}")
        try:
            env.get_wrapper_attr(MASKS_METHOD)
        except AttributeError:
            raise ValueError(f"CollisionFreeWrapper needs an env with {MASKS_METHOD}() (SearchCoverageEnv has it), "
                             f"got {env}") from None
        self.on_illegal = on_illegal
        self.n_refused = 0

    def action_masks(self) -> np.ndarray:
        return env_masks(self.env)

    def peek(self, action) -> float:
        return self.env.get_wrapper_attr("peek")(action)

    def step(self, action):
        mask = self.action_masks()
        a = int(np.asarray(action).reshape(()))
        if 0 <= a < len(mask) and not mask[a]:
            if self.on_illegal == "raise":
                self.n_refused += 1
                legal = np.flatnonzero(mask).tolist()
                raise IllegalActionError(f"action {a} is illegal here (legal actions: {legal}); refused")
        return self.env.step(action)
