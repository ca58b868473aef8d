"""Frozen configuration of the simulator, and all of its argument validation.

Units: lengths are in grid *cells* (the paper's unit), angles in degrees unless a name says
otherwise. Every check raises ``ValueError`` naming the argument and the value it got.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from typing import Any

from .contract import CLASSES, FLOOR, N_MAP_CLASSES, OBSTACLE, TARGET, WALL  # noqa: F401 (re-exported)

# The voxel map's class ids (from the observation contract, which adds the episode's trail).
CLASS_NAMES = CLASSES[:N_MAP_CLASSES]
N_CLASSES = N_MAP_CLASSES
# Classes filtered at the background voxel size; TARGET uses the target voxel size.
BACKGROUND_CLASSES = (WALL, FLOOR, OBSTACLE)



def _positive(name: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _non_negative(name: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")


MAX_RAYS = 4_000_000  # rays per scan (640 x 380 = 243,200 is the paper's Kinect)
MAX_VOXEL_KEYS = 20_000_000  # dense voxel grid cells over all classes (about 33 bytes each)


def _int_at_least(name: str, value: Any, low: int) -> None:
    if not isinstance(value, (int,)) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _pair(name: str, value: Any, kind: type) -> tuple:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair, got {value!r}") from None
    if isinstance(value, str) or any(isinstance(v, (bool, str)) or not isinstance(v, (int, float)) for v in (a, b)):
        raise ValueError(f"{name} must be a pair of numbers, got {value!r}")
    return kind(a), kind(b)


@dataclass(frozen=True)
class SceneConfig:
    """The world: a grid of cells, its walls, the targets and the clutter.

    Heights were not given by the paper. They are chosen here so that, in the default scene,
    the best reachable |T|+|F| is near the paper's V_max = 415 and |T|+|F|+|W| stays below
    512 at full coverage (see the README's calibration table).
    """

    name: str = "one_room"
    n_targets: int = 2
    target_radius: float = 0.2  # [cell] the paper's cylinders are 0.4 cells across
    target_height: float = 3.3  # [cell] T+F at full coverage nears 415, T+F+W stays <= 512
    wall_height: float = 0.85  # [cell] one background voxel layer (0.88) tall
    n_obstacles: int = 0  # clutter boxes: they block and occlude, and earn nothing
    obstacle_size: float = 0.6  # [cell] side of a clutter box's square footprint
    obstacle_height: float = 0.7  # [cell]

    def __post_init__(self) -> None:
        from .scene import SCENES  # the scene table (scene.py imports this module)

        if self.name not in SCENES:
            close = difflib.get_close_matches(str(self.name), list(SCENES), n=2, cutoff=0.3)
            hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise ValueError(f"scene must be one of {tuple(SCENES)}, got {self.name!r}{hint}")
        _int_at_least("n_targets", self.n_targets, 0)
        _int_at_least("n_obstacles", self.n_obstacles, 0)
        _positive("target_radius", self.target_radius)
        if self.target_radius >= 0.5:
            raise ValueError(f"target_radius must be < 0.5 cells (it sits in one cell), got {self.target_radius!r}")
        _positive("target_height", self.target_height)
        _positive("wall_height", self.wall_height)
        _positive("obstacle_size", self.obstacle_size)
        if self.obstacle_size >= 1.0:
            raise ValueError(f"obstacle_size must be < 1 cell, got {self.obstacle_size!r}")
        _positive("obstacle_height", self.obstacle_height)


@dataclass(frozen=True)
class SensorConfig:
    """A pinhole depth camera (the paper's Kinect v1, resolution cut to 640 x 380)."""

    fov: tuple[float, float] = (57.0, 43.0)  # [deg] horizontal, vertical
    resolution: tuple[int, int] = (640, 380)  # [px] width, height
    min_range: float = 0.5  # [cell] depth along the optical axis
    max_range: float = 5.0  # [cell]
    height: float = 1.6  # [cell] above the floor (where it first sees the floor: the env card, "Heights")
    pitch: float = 0.0  # [deg] downward tilt of the optical axis; the paper's sensor is level
    depth_noise: float = 0.0  # std of multiplicative depth noise (0.01 = 1 % of depth)
    dropout: float = 0.0  # probability that a pixel returns nothing

    def __post_init__(self) -> None:
        fov = _pair("sensor_fov", self.fov, float)
        for axis, v in zip(("horizontal", "vertical"), fov):
            if isinstance(v, bool) or not math.isfinite(v) or not 0.0 < v < 180.0:
                raise ValueError(f"sensor_fov ({axis}) must lie in (0, 180) degrees, got {self.fov!r}")
        res = self.resolution
        try:
            w, h = res
        except (TypeError, ValueError):
            raise ValueError(f"sensor_resolution must be a pair (width, height), got {res!r}") from None
        for v in (w, h):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"sensor_resolution must be two positive integers, got {res!r}")
        if w * h > MAX_RAYS:
            raise ValueError(f"sensor_resolution {res!r} casts {w * h:,} rays per scan; at most {MAX_RAYS:,} "
                             "(each ray array is several bytes per ray, per heading)")
        object.__setattr__(self, "fov", fov)
        object.__setattr__(self, "resolution", (int(w), int(h)))
        _positive("sensor_min_range", self.min_range)
        _positive("sensor_max_range", self.max_range)
        if self.max_range <= self.min_range:
            raise ValueError(
                f"sensor_max_range must exceed sensor_min_range, got {self.max_range!r} <= {self.min_range!r}"
            )
        _positive("sensor_height", self.height)
        if not isinstance(self.pitch, (int, float)) or isinstance(self.pitch, bool) or not -90.0 < self.pitch < 90.0:
            raise ValueError(f"sensor_pitch must lie in (-90, 90) degrees, got {self.pitch!r}")
        _non_negative("depth_noise", self.depth_noise)
        if not isinstance(self.dropout, (int, float)) or isinstance(self.dropout, bool) or not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout!r}")

    @property
    def noisy(self) -> bool:
        return self.depth_noise > 0 or self.dropout > 0


@dataclass(frozen=True)
class MapConfig:
    """The accumulated cloud: two voxel filters and the exported size."""

    background_voxel: float = 0.88  # [cell] walls, floor and clutter
    target_voxel: float = 0.22  # [cell] targets, finer so their shape shows
    max_points: int = 512  # rows of the observation after the agent row

    def __post_init__(self) -> None:
        _positive("background_voxel", self.background_voxel)
        _positive("target_voxel", self.target_voxel)
        _int_at_least("max_points", self.max_points, 1)


@dataclass(frozen=True)
class RewardConfig:
    """r_t = target_weight * d|T| + floor_weight * d|F|; a collision gives collision_reward."""

    collision_reward: float = 0.0  # the paper's C51 support starts at 0: the lost future is the penalty
    target_weight: float = 1.0
    floor_weight: float = 1.0

    def __post_init__(self) -> None:
        for name in ("collision_reward", "target_weight", "floor_weight"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")


@dataclass(frozen=True)
class MemoryConfig:
    """Optional episode memory in the observation (both off: the paper's observation)."""

    trail: bool = False  # visited cells become points of class "trail" with a recency feature
    trail_decay: float = 0.95  # recency of a cell = decay ** (steps since its last visit)
    trail_points: int = 64  # at most this many trail rows, the most recent visits kept
    time_feature: bool = False  # the agent row carries the fraction of the episode left
    time_horizon: int | None = None  # episode length for time_left; None: max_episode_steps
    frontier: bool = False  # unobserved cells next to observed floor become points of class "frontier"
    frontier_points: int = 64  # at most this many frontier rows, those nearest the agent kept

    def __post_init__(self) -> None:
        for name in ("trail", "time_feature", "frontier"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.trail_decay, (int, float)) or isinstance(self.trail_decay, bool) \
                or not 0.0 < self.trail_decay <= 1.0:
            raise ValueError(f"trail_decay must lie in (0, 1], got {self.trail_decay!r}")
        _int_at_least("trail_points", self.trail_points, 1)
        _int_at_least("frontier_points", self.frontier_points, 1)
        if self.time_horizon is not None:
            _int_at_least("time_horizon", self.time_horizon, 1)


@dataclass(frozen=True)
class EnvConfig:
    scene: SceneConfig = field(default_factory=SceneConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    map: MapConfig = field(default_factory=MapConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    max_episode_steps: int | None = 65  # None: no limit of its own (a TimeLimit wrapper decides)

    def __post_init__(self) -> None:
        if self.max_episode_steps is not None:
            _int_at_least("max_episode_steps", self.max_episode_steps, 1)
        if self.memory.time_feature and self.memory.time_horizon is None and self.max_episode_steps is None:
            raise ValueError(
                "time_feature=True needs the episode length: pass time_horizon=N (gym.make's max_episode_steps "
                "goes to its TimeLimit wrapper and never reaches the env), or max_episode_steps=N to the env itself"
            )
