"""Scene layouts: the static room geometry, random placement, and the occupancy grid.

Coordinates: cell ``(i, j)`` spans ``[i, i+1] x [j, j+1]`` in world units (cells); the agent and
the objects sit at cell centres ``(i + 0.5, j + 0.5)``. ``z`` is up, the floor is ``z = 0``.
Headings are 0..3 in quarter turns counter-clockwise from +x.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np

from . import contract
from .config import SceneConfig

# Unit steps for headings 0..3 (counter-clockwise quarter turns from +x).
HEADING_STEPS = np.array(contract.HEADING_STEPS, dtype=np.int64)


@dataclass(frozen=True)
class StaticScene:
    """What does not change between layouts: the walls and the cells objects may use."""

    name: str
    walls: np.ndarray  # (nx, ny) bool, True for a wall cell
    wall_boxes: np.ndarray  # (M, 4) float64 x0, y0, x1, y1 of merged wall runs
    wall_height: float  # [cell]
    object_cells: np.ndarray  # (P, 2) int64 cells where targets/obstacles may be placed

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape  # type: ignore[return-value]

    @property
    def key(self) -> tuple:
        """Identifies the static geometry, for caches shared between envs."""
        return (self.name, self.walls.shape, self.walls.tobytes(), self.wall_height)


@dataclass(frozen=True)
class Layout:
    """One episode's objects and start pose."""

    targets: np.ndarray  # (k, 2) int64 cells
    obstacles: np.ndarray  # (m, 2) int64 cells
    pose: tuple[int, int, int]  # cell x, cell y, heading 0..3


def _merge_runs(walls: np.ndarray) -> np.ndarray:
    """Cover the wall cells with few axis-aligned boxes: horizontal runs, merged vertically."""
    nx, ny = walls.shape
    runs: list[list[int]] = []  # x0, x1 (exclusive), y0, y1 (exclusive)
    open_runs: dict[tuple[int, int], list[int]] = {}
    for j in range(ny):
        row = walls[:, j]
        seen: set[tuple[int, int]] = set()
        i = 0
        while i < nx:
            if not row[i]:
                i += 1
                continue
            k = i
            while k < nx and row[k]:
                k += 1
            span = (i, k)
            if span in open_runs:
                open_runs[span][3] = j + 1
            else:
                run = [i, k, j, j + 1]
                runs.append(run)
                open_runs[span] = run
            seen.add(span)
            i = k
        for span in list(open_runs):
            if span not in seen:
                del open_runs[span]
    boxes = np.array([(r[0], r[2], r[1], r[3]) for r in runs], dtype=np.float64)
    return boxes.reshape(-1, 4)


def _inner_cells(free: np.ndarray) -> np.ndarray:
    """Free cells whose 8 neighbours are all free: objects there leave a way around them."""
    nx, ny = free.shape
    ok = np.zeros_like(free)
    inner = np.ones((nx - 2, ny - 2), dtype=bool)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            inner &= free[1 + dx : nx - 1 + dx, 1 + dy : ny - 1 + dy]
    ok[1:-1, 1:-1] = inner
    return np.argwhere(ok)


def _one_room(size: int = 13) -> np.ndarray:
    walls = np.zeros((size, size), dtype=bool)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    return walls


def _multi_room() -> np.ndarray:
    """Four 7 x 7 rooms on a 17 x 17 grid, joined by four one-cell doorways."""
    walls = _one_room(17)
    walls[8, :] = True
    walls[:, 8] = True
    for cell in MULTI_ROOM_DOORS:
        walls[cell] = False
    return walls


MULTI_ROOM_DOORS = ((8, 4), (8, 12), (4, 8), (12, 8))


@dataclass(frozen=True)
class SceneGeometry:
    """A scene's static part: ``walls()`` gives its (nx, ny) bool wall grid (a closed border),
    ``keep_clear`` the cells (doorways) that objects may not block, with their neighbours, and
    ``obstacles`` the env's default number of clutter boxes there."""

    walls: Callable[[], np.ndarray]
    keep_clear: tuple[tuple[int, int], ...] = ()
    obstacles: int = 0


# The one table of scenes: ``SceneConfig.name`` -> its geometry. Clutter is the open room with
# obstacles (``n_obstacles``, a config field). A new scene is one entry here (or
# register_scene), one env id in ``search_coverage_envs.ENV_IDS`` (register_env_id), and its tests.
SCENES: dict[str, SceneGeometry] = {
    "one_room": SceneGeometry(_one_room),
    "multi_room": SceneGeometry(_multi_room, MULTI_ROOM_DOORS),
    "clutter": SceneGeometry(_one_room, obstacles=3),
}


def register_scene(name: str, walls: Callable[[], np.ndarray], keep_clear: tuple[tuple[int, int], ...] = (),
                   obstacles: int = 0) -> None:
    """Add a scene under ``name`` (``SceneConfig(name=...)`` then accepts it)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a scene name must be a non-empty string, got {name!r}")
    if name in SCENES:
        raise ValueError(f"scene {name!r} is already registered")
    grid = np.asarray(walls())
    if grid.ndim != 2 or grid.dtype != bool or min(grid.shape) < 3:
        raise ValueError(f"scene {name!r}: walls() must give a 2-D bool grid of at least 3 x 3, got "
                         f"{grid.dtype} {grid.shape}")
    if not (grid[0].all() and grid[-1].all() and grid[:, 0].all() and grid[:, -1].all()):
        raise ValueError(f"scene {name!r}: the wall grid must have a closed border")
    SCENES[name] = SceneGeometry(walls, tuple(keep_clear), int(obstacles))


@cache
def _static(name: str, wall_height: float) -> StaticScene:
    geometry = SCENES[name]
    walls = np.array(geometry.walls(), dtype=bool)
    free = ~walls
    cells = _inner_cells(free)
    if geometry.keep_clear:
        # Keep doorways and the cells around them clear.
        door = np.zeros_like(walls)
        for x, y in geometry.keep_clear:
            door[max(x - 1, 0) : x + 2, max(y - 1, 0) : y + 2] = True
        cells = cells[~door[cells[:, 0], cells[:, 1]]]
    walls.setflags(write=False)
    boxes = _merge_runs(walls)
    boxes.setflags(write=False)
    cells.setflags(write=False)
    return StaticScene(name, walls, boxes, float(wall_height), cells)


def static_scene(cfg: SceneConfig) -> StaticScene:
    return _static(cfg.name, cfg.wall_height)


def occupancy(static: StaticScene, targets: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(nx, ny) bool grid, True where the agent may not stand."""
    grid = static.walls.copy()
    for cells in (targets, obstacles):
        if len(cells):
            grid[cells[:, 0], cells[:, 1]] = True
    return grid


def is_connected(blocked: np.ndarray) -> bool:
    """True when the free cells form one 4-connected region."""
    free = ~blocked
    start = np.argwhere(free)
    if len(start) == 0:
        return False
    reach = np.zeros_like(free)
    frontier = [tuple(start[0])]
    reach[frontier[0]] = True
    nx, ny = free.shape
    while frontier:
        x, y = frontier.pop()
        for dx, dy in HEADING_STEPS:
            u, v = x + dx, y + dy
            if 0 <= u < nx and 0 <= v < ny and free[u, v] and not reach[u, v]:
                reach[u, v] = True
                frontier.append((u, v))
    return bool(reach.sum() == free.sum())


def check_capacity(static: StaticScene, cfg: SceneConfig) -> None:
    """Raise when the scene cannot hold the requested objects."""
    n_objects = cfg.n_targets + cfg.n_obstacles
    n_cells = len(static.object_cells)
    if n_objects > n_cells - 1:
        raise ValueError(
            f"n_targets + n_obstacles = {n_objects} does not fit scene {cfg.name!r}: it has "
            f"{n_cells} cells for objects, and one must stay free for the agent"
        )


def sample_layout(static: StaticScene, cfg: SceneConfig, rng: np.random.Generator, max_tries: int = 200) -> Layout:
    """Targets and obstacles on distinct object cells, free cells connected, a legal start pose."""
    n_objects = cfg.n_targets + cfg.n_obstacles
    cells = static.object_cells
    for _ in range(max_tries):
        pick = rng.choice(len(cells), size=n_objects, replace=False) if n_objects else np.zeros(0, np.int64)
        chosen = cells[pick].reshape(-1, 2)
        targets, obstacles = chosen[: cfg.n_targets], chosen[cfg.n_targets :]
        blocked = occupancy(static, targets, obstacles)
        if n_objects and not is_connected(blocked):
            continue
        free = np.argwhere(~blocked)
        x, y = free[rng.integers(len(free))]
        return Layout(targets.copy(), obstacles.copy(), (int(x), int(y), int(rng.integers(4))))
    raise RuntimeError(f"could not place {n_objects} objects in scene {cfg.name!r} in {max_tries} tries")


def layout_from_options(static: StaticScene, cfg: SceneConfig, options: dict, fallback: Layout) -> Layout:
    """A layout fixed by ``reset(options=...)``; missing keys come from ``fallback``."""
    allowed = {"targets", "obstacles", "pose"}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict with keys among {sorted(allowed)}, got {options!r}")
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"reset options must be among {sorted(allowed)}, got unknown {sorted(unknown)}")
    nx, ny = static.shape

    def cells_of(name: str, default: np.ndarray) -> np.ndarray:
        if name not in options:
            return default
        value = options[name]
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is not None and arr.size == 0:
            arr = np.zeros((0, 2))
        if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or isinstance(value, str):
            raise ValueError(f"options[{name!r}] must be a list of (x, y) cells, got {value!r}")
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError(f"options[{name!r}] must be integer cells (x, y), got {value!r}")
        arr = arr.astype(np.int64)
        bad = (arr[:, 0] < 0) | (arr[:, 0] >= nx) | (arr[:, 1] < 0) | (arr[:, 1] >= ny)
        if bad.any() or (len(arr) and static.walls[arr[:, 0], arr[:, 1]].any()):
            raise ValueError(f"options[{name!r}] must be free cells inside the {nx}x{ny} grid, got {options[name]!r}")
        return arr

    targets = cells_of("targets", fallback.targets)
    obstacles = cells_of("obstacles", fallback.obstacles)
    for name, arr, most in (("targets", targets, cfg.n_targets), ("obstacles", obstacles, cfg.n_obstacles)):
        if len(arr) > most:
            raise ValueError(f"options[{name!r}] has {len(arr)} cells, more than n_{name}={most}")
    both = np.concatenate([targets, obstacles])
    if len(np.unique(both, axis=0)) != len(both):
        raise ValueError(f"targets and obstacles must be on distinct cells, got {both.tolist()}")
    blocked = occupancy(static, targets, obstacles)
    if ("targets" in options or "obstacles" in options) and not is_connected(blocked):
        raise ValueError(f"options: targets {targets.tolist()} and obstacles {obstacles.tolist()} cut the free cells "
                         "apart; the agent could never reach some of them")
    pose = fallback.pose
    if "pose" in options:
        value = options["pose"]
        try:
            parts = list(value)
            ok = len(parts) == 3 and not isinstance(value, str) and all(
                isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in parts)
        except TypeError:
            ok = False
        if not ok:
            raise ValueError(f"options['pose'] must be three integers (x, y, heading), got {value!r}")
        x, y, h = (int(v) for v in parts)
        if not (0 <= x < nx and 0 <= y < ny) or blocked[x, y] or h not in range(4):
            raise ValueError(f"options['pose'] must be a free cell and a heading in 0..3, got {options['pose']!r}")
        pose = (x, y, h)
    elif blocked[pose[0], pose[1]]:
        free = np.argwhere(~blocked)
        pose = (int(free[0, 0]), int(free[0, 1]), pose[2])
    return Layout(targets, obstacles, pose)
