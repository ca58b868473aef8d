"""The gathered cloud: a dense voxel grid per class, per-class counts, fixed-size export.

Each class has its own grid, so a voxel holding both floor and wall points counts once for
each (the reward counts floor voxels, whatever walls share them). Walls, floor and clutter use
the background voxel size (0.88 cells); targets use the target size (0.22 cells).

All voxels of all classes share one flat *key* space:
``key = block * n_bg + linear(ix, iy, iz)`` for the background classes (blocks 0..2 for
WALL, FLOOR, OBSTACLE), and ``3 * n_bg + linear(...)`` on the target grid. A voxel's
representative point is the mean of the hits that fell in it in the scan that first saw it.

Exported clouds never hold more than ``max_points`` points. When the map has more voxels than
that, points are left out in this priority: walls first, then clutter, then floor, targets
last; within a class the most recently seen go first. The map itself keeps every voxel, so
the counts (and the reward) are unaffected; ``dropped`` says how many were left out.
"""

from __future__ import annotations

import math

import numpy as np

try:  # FPS of 512 points is ~0.1 ms compiled and ~2 ms as a numpy loop.
    from numba import njit
except ImportError:  # pragma: no cover - numba is a declared dependency
    njit = None

from .config import FLOOR, N_CLASSES, OBSTACLE, TARGET, WALL, MapConfig

_BLOCK_OF_CLASS = np.array([0, 1, 3, 2])  # class id -> key block (WALL, FLOOR, TARGET, OBSTACLE)
_CLASS_OF_BLOCK = np.array([WALL, FLOOR, OBSTACLE, TARGET])
# Export drop order: first dropped first.
DROP_PRIORITY = (WALL, OBSTACLE, FLOOR, TARGET)


class VoxelMap:
    """Occupancy of the class grids over the box ``[0, nx] x [0, ny] x [0, z_top]``."""

    @staticmethod
    def key_count(extent, cfg) -> int:
        """How many voxel cells (all classes) a map of ``extent`` would allocate."""
        bg = math.prod(math.floor(e / cfg.background_voxel) + 1 for e in extent)
        tg = math.prod(math.floor(e / cfg.target_voxel) + 1 for e in extent)
        return 3 * bg + tg

    def __init__(self, extent: tuple[float, float, float], cfg: MapConfig) -> None:
        self.cfg = cfg
        self.extent = tuple(float(e) for e in extent)
        self.bg_dims = np.array([math.floor(e / cfg.background_voxel) + 1 for e in self.extent], dtype=np.int64)
        self.tg_dims = np.array([math.floor(e / cfg.target_voxel) + 1 for e in self.extent], dtype=np.int64)
        self.n_bg = int(np.prod(self.bg_dims))
        self.n_tg = int(np.prod(self.tg_dims))
        self.n_keys = 3 * self.n_bg + self.n_tg
        self.seen = np.zeros(self.n_keys, dtype=bool)
        self.rep = np.zeros((self.n_keys, 3), dtype=np.float64)
        self.counts = np.zeros(N_CLASSES, dtype=np.int64)
        self._order = np.empty(self.n_keys, dtype=np.int64)
        self._n = 0

    # ----------------------------------------------------------------------------- keys
    def keys(self, points: np.ndarray, classes: np.ndarray) -> np.ndarray:
        """Voxel keys (R,) of points (R, 3) with class ids (R,)."""
        points = np.asarray(points, dtype=np.float64)
        classes = np.asarray(classes)
        out = np.empty(len(points), dtype=np.int64)
        is_tg = classes == TARGET
        for sel, size, dims in ((is_tg, self.cfg.target_voxel, self.tg_dims), (~is_tg, self.cfg.background_voxel, self.bg_dims)):
            if sel.all():
                p, c = points, classes
            elif sel.any():
                p, c = points[sel], classes[sel]
            else:
                continue
            # Clamp below at 0: floor hits computed as z = -2e-16 would otherwise fall into layer -1.
            idx = np.floor(np.maximum(p, 0.0) / size).astype(np.int64)
            np.minimum(idx, dims - 1, out=idx)
            lin = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
            k = _BLOCK_OF_CLASS[c] * self.n_bg + lin
            if sel.all():
                return k
            out[sel] = k
        return out

    def key_class(self, keys: np.ndarray) -> np.ndarray:
        return _CLASS_OF_BLOCK[np.minimum(keys // self.n_bg, 3)]

    def class_counts(self, keys: np.ndarray) -> np.ndarray:
        """Per-class counts (N_CLASSES,) of a set of distinct keys."""
        return np.bincount(self.key_class(keys), minlength=N_CLASSES)

    # ----------------------------------------------------------------------------- update
    def new_keys(self, keys: np.ndarray) -> np.ndarray:
        """The keys, among distinct ``keys``, that the map has not seen."""
        return keys[~self.seen[keys]]

    def insert(self, keys: np.ndarray, reps: np.ndarray) -> np.ndarray:
        """Add distinct voxels ``keys`` (n,) with their points ``reps`` (n, 3).

        :return: the per-class counts (N_CLASSES,) of the voxels that were new
        """
        fresh = ~self.seen[keys]
        keys, reps = keys[fresh], reps[fresh]
        self.seen[keys] = True
        self.rep[keys] = reps
        self._order[self._n : self._n + len(keys)] = keys
        self._n += len(keys)
        gained = self.class_counts(keys)
        self.counts += gained
        return gained

    def clear(self) -> None:
        self.seen[self._order[: self._n]] = False
        self.counts[:] = 0
        self._n = 0

    @property
    def n_voxels(self) -> int:
        return self._n

    @property
    def order(self) -> np.ndarray:
        """Keys of all voxels, in the order they were first seen."""
        return self._order[: self._n]

    # ----------------------------------------------------------------------------- export
    def export(self, max_points: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """Points (n, 3), classes (n,) and the number left out to respect ``max_points``."""
        max_points = self.cfg.max_points if max_points is None else max_points
        keys = self.order
        cls = self.key_class(keys)
        dropped = max(len(keys) - max_points, 0)
        if dropped:
            keep = np.ones(len(keys), dtype=bool)
            left = dropped
            for c in DROP_PRIORITY:
                where = np.flatnonzero(cls == c)[::-1]  # newest first
                take = where[:left]
                keep[take] = False
                left -= len(take)
                if left == 0:
                    break
            keys, cls = keys[keep], cls[keep]
        return self.rep[keys], cls, dropped


def background_keys_of_cells(vmap: VoxelMap, cells: np.ndarray, cls: int, samples: int = 8) -> np.ndarray:
    """Distinct voxel keys that the floor of some cells (z = 0) touches, sampled on a fine grid."""
    s = (np.arange(samples) + 0.5) / samples
    gx, gy = np.meshgrid(s, s, indexing="ij")
    offs = np.stack([gx.ravel(), gy.ravel()], 1)  # (S, 2)
    xy = (cells[:, None, :] + offs[None]).reshape(-1, 2)
    pts = np.concatenate([xy, np.zeros((len(xy), 1))], 1)
    return np.unique(vmap.keys(pts, np.full(len(pts), cls)))


# --------------------------------------------------------------------------------- FPS
def _fps_numpy(xyz: np.ndarray) -> np.ndarray:
    n = len(xyz)
    order = np.empty(n, dtype=np.int64)
    d = np.full(n, np.inf, dtype=np.float32)
    i = 0
    for k in range(n):
        order[k] = i
        diff = xyz - xyz[i]
        np.minimum(d, (diff * diff).sum(1), out=d)
        d[i] = -1.0
        if k + 1 < n:
            i = int(d.argmax())
    return order


if njit is not None:

    @njit(cache=True, nogil=True)
    def _fps_numba(xyz):  # pragma: no cover - compiled
        n = xyz.shape[0]
        order = np.empty(n, dtype=np.int64)
        d = np.full(n, np.inf, dtype=np.float32)
        i = 0
        for k in range(n):
            order[k] = i
            d[i] = -1.0
            best = -1.0
            nxt = 0
            for j in range(n):
                if d[j] < 0.0:
                    continue
                dx = xyz[j, 0] - xyz[i, 0]
                dy = xyz[j, 1] - xyz[i, 1]
                dz = xyz[j, 2] - xyz[i, 2]
                dd = np.float32(dx * dx + dy * dy + dz * dz)
                if dd < d[j]:
                    d[j] = dd
                if d[j] > best:
                    best = d[j]
                    nxt = j
            i = nxt
        return order


def fps_order(xyz: np.ndarray) -> np.ndarray:
    """Farthest-point order of the rows of ``xyz`` (n, 3), starting at row 0.

    Squared distances in float32; ties go to the lowest row, as ``argmax`` does.
    """
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    if njit is not None:
        return _fps_numba(xyz)
    return _fps_numpy(xyz)
