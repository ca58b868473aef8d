"""A pinhole depth camera with analytic, vectorized ray casting (numpy only).

The camera looks along its optical axis from ``(x, y, height)``. Every ray direction is scaled
so that its component along the optical axis is 1, so a ray parameter ``t`` *is* the depth
(what a Kinect reports), and the range cut ``min_range <= t <= max_range`` is a depth cut.

Geometry it casts against:
- the floor plane ``z = 0`` inside the grid;
- axis-aligned boxes: wall runs (class WALL) and clutter boxes (class OBSTACLE);
- vertical cylinders standing on the floor: the targets (class TARGET), side and top cap.
"""

from __future__ import annotations

import math

import numpy as np

from .config import FLOOR, OBSTACLE, TARGET, WALL, SensorConfig

_INF = np.inf


class DepthCamera:
    """Ray directions for the four grid headings, and the casts against the scene primitives."""

    def __init__(self, cfg: SensorConfig) -> None:
        self.cfg = cfg
        w, h = cfg.resolution
        tan_h = math.tan(math.radians(cfg.fov[0]) / 2)
        tan_v = math.tan(math.radians(cfg.fov[1]) / 2)
        # Pixel centres; column 0 is the left edge of the image, row 0 the top.
        a = tan_h * (1.0 - 2.0 * (np.arange(w) + 0.5) / w)  # (W,) leftward
        b = tan_v * (1.0 - 2.0 * (np.arange(h) + 0.5) / h)  # (H,) upward
        p = math.radians(cfg.pitch)
        self.axes = [self._axis(heading, p) for heading in range(4)]
        dirs = []
        for fwd, left, up in self.axes:
            d = fwd[None, None, :] + a[None, :, None] * left + b[:, None, None] * up  # (H, W, 3)
            dirs.append(d.reshape(-1, 3))
        self.dirs = np.stack(dirs)  # (4, R, 3), rows in image order (row-major over H, W)
        self.dirs.setflags(write=False)

    @staticmethod
    def _axis(heading: int, pitch: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Optical axis, left and up unit vectors; the pitch tilts the axis down."""
        th = heading * math.pi / 2
        fwd = np.array([math.cos(th), math.sin(th), 0.0])
        left = np.array([-math.sin(th), math.cos(th), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        return (math.cos(pitch) * fwd - math.sin(pitch) * up, left, math.sin(pitch) * fwd + math.cos(pitch) * up)

    @property
    def n_rays(self) -> int:
        return self.dirs.shape[1]

    def origin(self, x: int, y: int) -> np.ndarray:
        return np.array([x + 0.5, y + 0.5, self.cfg.height])

    def rects_of_boxes(self, origin: np.ndarray, heading: int, lo: np.ndarray, hi: np.ndarray) -> list:
        """Per box ``[lo, hi]`` (M, 3): the image rectangle (r0, r1, c0, c1) its rays lie in, or None.

        A box's image lies inside the projection of its 8 corners, so casting only those pixels
        loses nothing. Boxes wholly out of depth range are skipped: whatever they hide is farther
        still, so out of range too.
        """
        cfg = self.cfg
        w, h = cfg.resolution
        fwd, left, up = self.axes[heading]
        tan_h = math.tan(math.radians(cfg.fov[0]) / 2)
        tan_v = math.tan(math.radians(cfg.fov[1]) / 2)
        rects: list = []
        for b_lo, b_hi in zip(lo, hi):
            pts = b_lo + _CORNERS * (b_hi - b_lo) - origin  # (8, 3)
            depth = pts @ fwd
            if depth.max() < cfg.min_range or depth.min() > cfg.max_range:
                rects.append(None)
                continue
            if depth.min() <= 1e-6:
                # The box straddles the image plane: take every pixel.
                c0, c1, r0, r1 = 0, w, 0, h
            else:
                u = (pts @ left) / depth / tan_h  # +1 at the left edge
                v = (pts @ up) / depth / tan_v  # +1 at the top edge
                c0 = int(np.floor((1.0 - u.max()) * w / 2)) - 1
                c1 = int(np.ceil((1.0 - u.min()) * w / 2)) + 1
                r0 = int(np.floor((1.0 - v.max()) * h / 2)) - 1
                r1 = int(np.ceil((1.0 - v.min()) * h / 2)) + 1
            c0, c1, r0, r1 = max(c0, 0), min(c1, w), max(r0, 0), min(r1, h)
            rects.append((r0, r1, c0, c1) if c0 < c1 and r0 < r1 else None)
        return rects

    def rect_pixels(self, rect: tuple[int, int, int, int]) -> np.ndarray:
        """Flat ray indices of an image rectangle (r0, r1, c0, c1)."""
        r0, r1, c0, c1 = rect
        w = self.cfg.resolution[0]
        return (np.arange(r0, r1)[:, None] * w + np.arange(c0, c1)[None, :]).ravel()


_CORNERS = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)  # (8, 3)


def cast_floor(origin: np.ndarray, dirs: np.ndarray, extent: tuple[float, float]) -> np.ndarray:
    """Depth to the floor plane z = 0 inside ``[0, nx] x [0, ny]``; inf where it misses. (R,)"""
    dz = dirs[:, 2]
    t = np.full(len(dirs), _INF)
    down = dz < 0
    t[down] = -origin[2] / dz[down]
    x = origin[0] + t * dirs[:, 0]
    y = origin[1] + t * dirs[:, 1]
    with np.errstate(invalid="ignore"):
        inside = (x >= 0) & (x <= extent[0]) & (y >= 0) & (y <= extent[1])
    t[~inside] = _INF
    return t


def cast_boxes(origin: np.ndarray, dirs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test of rays against axis-aligned boxes. The origin must lie outside every box.

    One box at a time, on contiguous per-axis components, so the work is a few (R,) passes
    per box rather than a (R, M, 3) tensor.

    :param origin: (3,) ray origin
    :param dirs: (R, 3) ray directions
    :param lo: (M, 3) box minimum corners; ``hi`` the maximum corners
    :return: depth (R,) of the nearest box hit (inf on a miss), and the box index (R,) (-1 on a miss)
    """
    n = len(dirs)
    t_best = np.full(n, _INF)
    idx = np.full(n, -1, dtype=np.int64)
    if len(lo) == 0 or n == 0:
        return t_best, idx
    comps = [np.ascontiguousarray(dirs[:, k]) for k in range(3)]
    with np.errstate(divide="ignore"):
        invs = [1.0 / c for c in comps]  # +-inf on axis-parallel rays
    near = np.empty(n)
    far = np.empty(n)
    ta = np.empty(n)
    tb = np.empty(n)
    with np.errstate(invalid="ignore"):
        for m in range(len(lo)):
            near.fill(-_INF)
            far.fill(_INF)
            for k in range(3):
                np.multiply(lo[m, k] - origin[k], invs[k], out=ta)
                np.multiply(hi[m, k] - origin[k], invs[k], out=tb)
                # A parallel ray gives +-inf (or nan at 0 * inf, when it grazes a face):
                # fmin/fmax ignore the nan, so "inside the slab" reads as "any t".
                np.fmax(near, np.fmin(ta, tb), out=near)
                np.fmin(far, np.fmax(ta, tb), out=far)
            hit = (near <= far) & (near > 0) & (near < t_best)
            t_best[hit] = near[hit]
            idx[hit] = m
    return t_best, idx


def cast_cylinders(
    origin: np.ndarray, dirs: np.ndarray, centers: np.ndarray, radius: float, height: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rays against vertical cylinders standing on z = 0 (side and top cap).

    :param centers: (K, 2) cylinder axes (x, y)
    :return: depth (R,) of the nearest hit (inf on a miss), and the cylinder index (R,) (-1)
    """
    n = len(dirs)
    t_best = np.full(n, _INF)
    idx = np.full(n, -1, dtype=np.int64)
    if len(centers) == 0 or n == 0:
        return t_best, idx
    dx, dy, dz = (np.ascontiguousarray(dirs[:, k]) for k in range(3))
    a = dx * dx + dy * dy
    r2 = radius * radius
    with np.errstate(invalid="ignore", divide="ignore"):
        inv2a = 0.5 / a
        t_top = (height - origin[2]) / dz if origin[2] > height else None
        for k, (cx, cy) in enumerate(centers):
            ox, oy = origin[0] - cx, origin[1] - cy
            b = 2.0 * (dx * ox + dy * oy)
            disc = b * b - 4.0 * a * (ox * ox + oy * oy - r2)
            t = (-b - np.sqrt(disc)) * inv2a  # the entering root; the origin is outside
            z = origin[2] + t * dz
            ok = (disc >= 0) & (t > 0) & (z >= 0) & (z <= height)
            if t_top is not None:
                # Seen from above the top, a ray enters through the cap or not at all.
                px, py = ox + t_top * dx, oy + t_top * dy
                top = (t_top > 0) & (px * px + py * py <= r2)
                t = np.where(top, t_top, t)
                ok |= top
            ok &= t < t_best
            t_best = np.where(ok, t, t_best)
            idx = np.where(ok, k, idx)
    return t_best, idx


def cast_static(origin: np.ndarray, dirs: np.ndarray, extent, wall_lo, wall_hi) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit on the floor or a wall: depth (R,) and class (R,) (-1 on a miss)."""
    t_floor = cast_floor(origin, dirs, extent)
    t_wall, _ = cast_boxes(origin, dirs, wall_lo, wall_hi)
    t = np.minimum(t_floor, t_wall)
    cls = np.where(t_wall <= t_floor, WALL, FLOOR)
    cls = np.where(np.isfinite(t), cls, -1)
    return t, cls


def cast_dynamic(origin, dirs, targets_xy, radius, height, obs_lo, obs_hi) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit on a target cylinder or a clutter box: depth (R,) and class (R,) (-1)."""
    t_tg, _ = cast_cylinders(origin, dirs, targets_xy, radius, height)
    t_ob, _ = cast_boxes(origin, dirs, obs_lo, obs_hi)
    t = np.minimum(t_tg, t_ob)
    cls = np.where(t_tg <= t_ob, TARGET, OBSTACLE)
    return t, np.where(np.isfinite(t), cls, -1)


def apply_noise(t: np.ndarray, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """Multiplicative Gaussian depth noise and pixel dropout (both off by default)."""
    if cfg.depth_noise > 0:
        t = t * (1.0 + cfg.depth_noise * rng.standard_normal(len(t)))
    if cfg.dropout > 0:
        t = np.where(rng.random(len(t)) < cfg.dropout, _INF, t)
    return t
