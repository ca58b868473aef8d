"""The observation and action contract: the one place that spells a channel or an action.

numpy only, no torch, no gymnasium. The env writes observations with it; the agent side (the
replay codec, the extractor, the baselines, the plots) reads them with it.

**Actions** are :class:`Action`, in the agent's frame. A pose is ``(x, y, heading)`` with the
heading in quarter turns counter-clockwise from +x (:data:`HEADING_STEPS`); :func:`next_pose`
is the geometry of one action (legality is the env's business).

**Observations** are ``(1 + max_points, C)`` float32 rows. :class:`ObsLayout` names the
channels, which grow with the env's memory options::

    x y z cos sin [time_left] [visits] is_agent is_wall is_floor is_target is_obstacle [is_trail] [is_frontier] valid

- ``x y z``: the normalised position (:func:`to_normalised`); ``cos sin``: the heading, on
  the agent row only; ``time_left`` (``time_feature=True``): the fraction of the episode
  left, on the agent row only; ``visits`` (``trail=True``): on trail rows, the recency of
  the cell's last visit (1 = now, decaying per step);
- one one-hot class per valid row (:data:`CLASSES`, ``trail`` only with ``trail=True``,
  ``frontier`` only with ``frontier=True``: unobserved cells that border observed floor);
- ``valid``, always the last channel: 1 for the agent row and the points, 0 for padding.

The env's observation space carries its layout (:class:`search_coverage_envs.spaces.PointCloudBox`)
and :meth:`ObsLayout.of_space` reads it. Without it (a model saved before the frontier option,
whose space is a plain ``Box``) the channel count names the layout: the option sets without the
frontier each have their own count (:meth:`ObsLayout.from_n_channels`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property

import numpy as np


class Action(IntEnum):
    """The six actions, in the agent's frame."""

    FORWARD = 0
    BACKWARD = 1
    LEFT = 2
    RIGHT = 3
    ROTATE_CW = 4
    ROTATE_CCW = 5


# The info key of the legal actions (int8, (6,)) of the observation a step returns: gymnasium's
# convention (Taxi). It survives a VecEnv's auto-reset with the terminal observation.
ACTION_MASK_KEY = "action_mask"

ACTION_NAMES = tuple(a.name.lower() for a in Action)
N_ACTIONS = len(Action)
MOVES = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)

# Unit steps of headings 0..3 (counter-clockwise quarter turns from +x).
HEADING_STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))
# Quarter turns from the heading to each move's direction.
MOVE_OFFSET = {Action.FORWARD: 0, Action.BACKWARD: 2, Action.LEFT: 1, Action.RIGHT: 3}


_OFFSETS = tuple(MOVE_OFFSET[a] for a in MOVES)  # by action index: plain ints on the env's hot path
_CW, _CCW = int(Action.ROTATE_CW), int(Action.ROTATE_CCW)


def next_pose(pose: tuple[int, int, int], action: int) -> tuple[int, int, int]:
    """The pose after ``action`` (0..5) from ``pose``, ignoring obstacles."""
    x, y, h = pose
    if action == _CW:
        return (x, y, (h - 1) % 4)
    if action == _CCW:
        return (x, y, (h + 1) % 4)
    dx, dy = HEADING_STEPS[(h + _OFFSETS[action]) % 4]
    return (x + dx, y + dy, h)


def heading_vector(heading: int) -> tuple[float, float]:
    """(cos, sin) of a heading in quarter turns."""
    dx, dy = HEADING_STEPS[heading % 4]
    return float(dx), float(dy)


# Point classes (the map's class ids; the agent row is not a map class).
WALL, FLOOR, TARGET, OBSTACLE, TRAIL, FRONTIER = range(6)
CLASSES = ("wall", "floor", "target", "obstacle", "trail", "frontier")
N_MAP_CLASSES = 4  # the voxel map's classes; the trail and the frontier are the episode's own


def scale(grid_shape: tuple[int, int]) -> float:
    """Half the grid's longer side: the unit of normalised coordinates."""
    return max(grid_shape) / 2.0


def to_normalised(xyz: np.ndarray, grid_shape: tuple[int, int]) -> np.ndarray:
    """World coordinates in cells (..., 3) -> the observation's, centred on the grid."""
    nx, ny = grid_shape
    return (np.asarray(xyz, dtype=np.float64) - np.array([nx / 2.0, ny / 2.0, 0.0])) / scale(grid_shape)


def to_world(xyz: np.ndarray, grid_shape: tuple[int, int]) -> np.ndarray:
    """The observation's coordinates (..., 3) -> world coordinates in cells."""
    nx, ny = grid_shape
    return np.asarray(xyz, dtype=np.float64) * scale(grid_shape) + np.array([nx / 2.0, ny / 2.0, 0.0])


@dataclass(frozen=True)
class ObsLayout:
    """Named channels of the observation, for a set of env options.

    :param trail: the episode's visited cells are points of class ``trail`` with a ``visits``
        (recency) feature
    :param time_feature: the agent row carries ``time_left``
    :param frontier: unobserved cells that border observed floor are points of class ``frontier``
    """

    trail: bool = False
    time_feature: bool = False
    frontier: bool = False

    @cached_property
    def channels(self) -> tuple[str, ...]:
        ch = ["x", "y", "z", "cos", "sin"]
        if self.time_feature:
            ch.append("time_left")
        if self.trail:
            ch.append("visits")
        ch.append("is_agent")
        ch += [f"is_{c}" for c in self.classes]
        return (*ch, "valid")

    @cached_property
    def classes(self) -> tuple[str, ...]:
        """The point classes, in one-hot order (the agent row's ``is_agent`` comes first)."""
        return tuple(CLASSES[c] for c in self.class_ids)

    @cached_property
    def class_ids(self) -> tuple[int, ...]:
        """The class ids (WALL, FLOOR, ...) of the one-hot columns, in order."""
        return (*range(N_MAP_CLASSES), *((TRAIL,) if self.trail else ()), *((FRONTIER,) if self.frontier else ()))

    @cached_property
    def class_columns(self) -> np.ndarray:
        """Class id -> its one-hot channel (-1 for a class this layout lacks), for fancy indexing."""
        cols = np.full(len(CLASSES), -1, dtype=np.int64)
        start = self.index("is_agent") + 1
        cols[list(self.class_ids)] = start + np.arange(len(self.class_ids))
        return cols

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    def index(self, name: str) -> int:
        try:
            return self.channels.index(name)
        except ValueError:
            raise KeyError(f"no channel {name!r} in this layout; channels: {self.channels}") from None

    @property
    def xyz(self) -> slice:
        return slice(0, 3)

    @property
    def heading(self) -> slice:
        """cos, sin (agent row)."""
        return slice(3, 5)

    @property
    def valid(self) -> int:
        return self.n_channels - 1

    @property
    def onehot(self) -> slice:
        """is_agent, then one channel per class."""
        start = self.index("is_agent")
        return slice(start, start + 1 + len(self.classes))

    def class_channel(self, cls: int) -> int:
        """The one-hot channel of class ``cls`` (WALL, FLOOR, TARGET, OBSTACLE, TRAIL, FRONTIER)."""
        if cls not in self.class_ids:
            names = {c: CLASSES[c] for c in self.class_ids}
            raise ValueError(f"class must be one of this layout's {names}, got {cls!r}")
        return int(self.class_columns[cls])

    @property
    def agent_scalars(self) -> tuple[int, ...]:
        """Channels set on the agent row only (besides xyz and the one-hot)."""
        idx = [3, 4]
        if self.time_feature:
            idx.append(self.index("time_left"))
        return tuple(idx)

    @property
    def row_scalars(self) -> tuple[int, ...]:
        """Continuous per-row channels of the points (besides xyz)."""
        return (self.index("visits"),) if self.trail else ()

    @classmethod
    def from_n_channels(cls, n_channels: int) -> ObsLayout:
        """The layout without the frontier that has ``n_channels`` channels (each of those option
        sets has its own count; a frontier layout is known only from its space, :meth:`of_space`)."""
        for layout in COUNTED_LAYOUTS:
            if layout.n_channels == n_channels:
                return layout
        counts = {(lay.trail, lay.time_feature): lay.n_channels for lay in COUNTED_LAYOUTS}
        raise ValueError(f"no observation layout has {n_channels} channels; (trail, time_feature) -> channels: {counts} "
                         "(a frontier observation names its layout in its space, a PointCloudBox)")

    @classmethod
    def from_shape(cls, shape: tuple[int, ...]) -> ObsLayout:
        """The layout of an observation space's shape ``(N, C)``."""
        if len(shape) != 2:
            raise ValueError(f"point-cloud observations are (N, C), got shape {tuple(shape)}")
        return cls.from_n_channels(int(shape[1]))

    @classmethod
    def of_space(cls, space) -> ObsLayout:
        """The layout of an observation space: the one it carries (the env's
        :class:`search_coverage_envs.spaces.PointCloudBox`), else the one its shape names."""
        layout = getattr(space, "layout", None)
        if isinstance(layout, ObsLayout):
            if len(space.shape) != 2 or space.shape[1] != layout.n_channels:
                raise ValueError(f"the space's shape {tuple(space.shape)} does not have its layout's "
                                 f"{layout.n_channels} channels {layout.channels}")
            return layout
        return cls.from_shape(tuple(space.shape))

    def world_points(self, obs: np.ndarray, grid_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """The valid point rows of one observation (agent row excluded): world xyz (n, 3) and
        class ids (n,)."""
        obs = np.asarray(obs)
        valid = obs[:, self.valid] > 0.5
        valid[0] = False
        oh = self.onehot
        cls = np.asarray(self.class_ids, dtype=np.int64)[obs[valid, oh.start + 1 : oh.stop].argmax(1)]
        return to_world(obs[valid, self.xyz], grid_shape), cls


ALL_LAYOUTS = tuple(ObsLayout(trail=t, time_feature=f, frontier=b) for b in (False, True) for t in (False, True)
                    for f in (False, True))
COUNTED_LAYOUTS = tuple(lay for lay in ALL_LAYOUTS if not lay.frontier)  # told apart by their channel count
BASE = ObsLayout()
