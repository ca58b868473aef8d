"""The observation space: a ``Box`` that carries the :class:`~search_coverage_envs.contract.ObsLayout`
of its channels.

The agent side reads a space's layout with :meth:`ObsLayout.of_space`. The channel count alone
cannot name every layout (the frontier class and the time feature each add one channel), so
the space says it. SB3 pickles the space into a saved model, so a loaded model knows its layout
too. A model saved with a plain ``Box`` (before this space) falls back to the count.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .contract import ObsLayout


class PointCloudBox(spaces.Box):
    """``Box(-1, 1, (rows, layout.n_channels), float32)`` with its ``layout``.

    Equal to another ``Box`` of the same bounds when that one has no layout (a model saved
    before this space still loads into the env), and unequal when both carry layouts that
    differ (a frontier model is refused by an env whose time feature gives the same count).
    """

    def __init__(self, layout: ObsLayout, rows: int, seed: int | np.random.Generator | None = None) -> None:
        if not isinstance(layout, ObsLayout):
            raise ValueError(f"layout must be an ObsLayout, got {layout!r}")
        if isinstance(rows, bool) or not isinstance(rows, (int, np.integer)) or rows < 1:
            raise ValueError(f"rows must be a positive integer, got {rows!r}")
        super().__init__(-1.0, 1.0, shape=(int(rows), layout.n_channels), dtype=np.float32, seed=seed)
        self.layout = layout

    def __eq__(self, other) -> bool:
        if not super().__eq__(other):
            return False
        theirs = getattr(other, "layout", None)
        return theirs is None or theirs == self.layout

    __hash__ = None  # as Box: mutable, compared by value

    def __repr__(self) -> str:
        return f"PointCloudBox(-1.0, 1.0, {self.shape}, {self.dtype}, channels={' '.join(self.layout.channels)})"
