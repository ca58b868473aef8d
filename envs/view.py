"""What one scan from a pose adds to the map: distinct voxel keys and their points.

Two paths give the same voxels:

- ``exact``: cast every ray against everything (the reference, and the path used with depth
  noise or dropout, which are drawn per scan).
- the default, fast path: walls and floor never move, and poses lie on the grid, so the
  static part of each pose's view is cast once and cached as (voxel keys, ray counts, point
  sums). Per scan only the rays inside the screen rectangles of the targets and clutter are
  cast; where an object is nearer than the static hit, that ray's static contribution is
  taken back out of the cached counts, so occlusion stays exact.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .config import OBSTACLE, TARGET, SceneConfig, SensorConfig
from .scene import Layout, StaticScene
from .sensor import DepthCamera, apply_noise, cast_boxes, cast_cylinders, cast_dynamic, cast_static
from .voxel_map import VoxelMap


class StaticViewCache:
    """The static views of grid poses, one table per scene and sensor configuration.

    Envs of the same configuration in one process (a VecEnv's, or one env over many episodes)
    share one table, so each pose is cast once. A table holds at most one view per grid pose
    (4 headings x the free cells: 484 for the paper's room, a few MB), and at most
    ``max_configs`` tables are kept, the least recently used dropped first, so a process that
    sweeps sensor settings does not grow without bound. Views are read-only arrays.
    """

    def __init__(self, max_configs: int = 8) -> None:
        self.max_configs = max_configs
        self._tables: OrderedDict[tuple, dict] = OrderedDict()

    def table(self, config_key: tuple) -> dict:
        """The pose -> view table of one configuration (made on first use)."""
        t = self._tables.get(config_key)
        if t is None:
            t = self._tables[config_key] = {}
            while len(self._tables) > self.max_configs:
                self._tables.popitem(last=False)
        self._tables.move_to_end(config_key)
        return t

    def clear(self) -> None:
        self._tables.clear()

    def __len__(self) -> int:
        return len(self._tables)


STATIC_VIEWS = StaticViewCache()


def _distinct_mean(keys: np.ndarray, points: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct keys (sorted), their ray counts and their point sums.

    Keys index a dense space of a few tens of thousands, so bincount beats a sort.
    """
    counts = np.bincount(keys, minlength=n_keys)
    ukeys = np.flatnonzero(counts)
    sums = np.stack([np.bincount(keys, points[:, k], minlength=n_keys)[ukeys] for k in range(3)], 1)
    return ukeys, counts[ukeys].astype(np.float64), sums


class ViewModel:
    """Scans the scene from grid poses, for one env."""

    def __init__(self, camera: DepthCamera, static: StaticScene, scene_cfg: SceneConfig, vmap: VoxelMap) -> None:
        self.camera = camera
        self.static = static
        self.scene_cfg = scene_cfg
        self.vmap = vmap
        self.extent = (float(static.shape[0]), float(static.shape[1]))
        self.wall_lo = np.concatenate([static.wall_boxes[:, :2], np.zeros((len(static.wall_boxes), 1))], 1)
        self.wall_hi = np.concatenate(
            [static.wall_boxes[:, 2:], np.full((len(static.wall_boxes), 1), static.wall_height)], 1
        )
        s: SensorConfig = camera.cfg
        self._static_views = STATIC_VIEWS.table(
            (static.key, s.fov, s.resolution, s.min_range, s.max_range, s.height, s.pitch,
             vmap.cfg.background_voxel, vmap.cfg.target_voxel))
        self.set_layout(Layout(np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), (1, 1, 0)))

    def set_layout(self, layout: Layout) -> None:
        cfg = self.scene_cfg
        self.targets_xy = layout.targets.astype(np.float64) + 0.5  # (k, 2)
        half = cfg.obstacle_size / 2
        centres = layout.obstacles.astype(np.float64) + 0.5
        self.obs_lo = np.concatenate([centres - half, np.zeros((len(centres), 1))], 1)  # (m, 3)
        self.obs_hi = np.concatenate([centres + half, np.full((len(centres), 1), cfg.obstacle_height)], 1)
        r, h = cfg.target_radius, cfg.target_height
        k = len(self.targets_xy)
        tg_lo = np.concatenate([self.targets_xy - r, np.zeros((k, 1))], 1)
        tg_hi = np.concatenate([self.targets_xy + r, np.full((k, 1), h)], 1)
        self.dyn_lo = np.concatenate([tg_lo, self.obs_lo])  # bounding boxes of everything that moves
        self.dyn_hi = np.concatenate([tg_hi, self.obs_hi])

    # ------------------------------------------------------------------------- casting
    def _cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t_st, c_st = cast_static(origin, dirs, self.extent, self.wall_lo, self.wall_hi)
        cfg = self.scene_cfg
        t_dy, c_dy = cast_dynamic(
            origin, dirs, self.targets_xy, cfg.target_radius, cfg.target_height, self.obs_lo, self.obs_hi
        )
        return t_st, c_st, t_dy, c_dy

    def _points(self, origin, dirs, t, cls) -> tuple[np.ndarray, np.ndarray]:
        """Hits in the depth range, as voxel keys and points (z of floor hits exactly 0)."""
        s = self.camera.cfg
        ok = (t >= s.min_range) & (t <= s.max_range) & (cls >= 0)
        t, cls, dirs = t[ok], cls[ok], dirs[ok]
        pts = origin + t[:, None] * dirs
        return self.vmap.keys(pts, cls), pts

    def scan_exact(self, pose: tuple[int, int, int], rng: np.random.Generator | None = None):
        """Cast every ray: distinct keys (n,) and representative points (n, 3)."""
        x, y, heading = pose
        origin = self.camera.origin(x, y)
        dirs = self.camera.dirs[heading]
        t_st, c_st, t_dy, c_dy = self._cast(origin, dirs)
        t = np.minimum(t_st, t_dy)
        cls = np.where(t_dy < t_st, c_dy, c_st)
        if rng is not None and self.camera.cfg.noisy:
            t = apply_noise(t, self.camera.cfg, rng)
        keys, pts = self._points(origin, dirs, t, cls)
        ukeys, counts, sums = _distinct_mean(keys, pts, self.vmap.n_keys)
        return ukeys, sums / counts[:, None]

    def _static_view(self, pose: tuple[int, int, int]):
        key = tuple(pose)
        view = self._static_views.get(key)
        if view is None:
            x, y, heading = pose
            origin = self.camera.origin(x, y)
            dirs = self.camera.dirs[heading]
            t, cls = cast_static(origin, dirs, self.extent, self.wall_lo, self.wall_hi)
            view = _distinct_mean(*self._points(origin, dirs, t, cls), self.vmap.n_keys)
            for arr in view:
                arr.setflags(write=False)
            self._static_views[key] = view
        return view

    def scan(self, pose: tuple[int, int, int], rng: np.random.Generator | None = None):
        """Distinct voxel keys (n,) seen from ``pose`` and their representative points (n, 3)."""
        if self.camera.cfg.noisy:
            return self.scan_exact(pose, rng)
        x, y, heading = pose
        origin = self.camera.origin(x, y)
        ukeys, counts, sums = self._static_view(pose)
        rects = self.camera.rects_of_boxes(origin, heading, self.dyn_lo, self.dyn_hi)
        # Cast each object on its own rectangle only; keep the nearest hit per ray.
        n_tg = len(self.targets_xy)
        cfg = self.scene_cfg
        pix_l, t_l, c_l = [], [], []
        dirs_all = self.camera.dirs[heading]
        for j, rect in enumerate(rects):
            if rect is None:
                continue
            pix = self.camera.rect_pixels(rect)
            d = dirs_all[pix]
            if j < n_tg:
                t, _ = cast_cylinders(origin, d, self.targets_xy[j : j + 1], cfg.target_radius, cfg.target_height)
                c = TARGET
            else:
                t, _ = cast_boxes(origin, d, self.dyn_lo[j : j + 1], self.dyn_hi[j : j + 1])
                c = OBSTACLE
            hit = np.isfinite(t)
            pix_l.append(pix[hit])
            t_l.append(t[hit])
            c_l.append(np.full(int(hit.sum()), c))
        if not pix_l or sum(len(p) for p in pix_l) == 0:
            return ukeys, sums / counts[:, None]
        pix, t_dy, c_dy = np.concatenate(pix_l), np.concatenate(t_l), np.concatenate(c_l)
        if len(rects) > 1:
            # Rays that hit several objects keep the nearest.
            order = np.lexsort((t_dy, pix))
            pix, t_dy, c_dy = pix[order], t_dy[order], c_dy[order]
            first = np.ones(len(pix), dtype=bool)
            first[1:] = pix[1:] != pix[:-1]
            pix, t_dy, c_dy = pix[first], t_dy[first], c_dy[first]
        dirs = dirs_all[pix]
        t_st, c_st = cast_static(origin, dirs, self.extent, self.wall_lo, self.wall_hi)
        hidden = t_dy < t_st
        # Take the hidden rays' static hits back out of the cached view.
        h_keys, h_pts = self._points(origin, dirs[hidden], t_st[hidden], c_st[hidden])
        if len(h_keys):
            pos = np.searchsorted(ukeys, h_keys)
            counts = counts - np.bincount(pos, minlength=len(ukeys))
            sums = sums - np.stack([np.bincount(pos, h_pts[:, k], minlength=len(ukeys)) for k in range(3)], 1)
            keep = counts > 0
            ukeys, counts, sums = ukeys[keep], counts[keep], sums[keep]
        d_keys, d_pts = self._points(origin, dirs[hidden], t_dy[hidden], c_dy[hidden])
        reps = sums / counts[:, None]
        if len(d_keys) == 0:
            return ukeys, reps
        dk, dc, ds = _distinct_mean(d_keys, d_pts, self.vmap.n_keys)
        return np.concatenate([ukeys, dk]), np.concatenate([reps, ds / dc[:, None]])
