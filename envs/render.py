"""Top-down ``rgb_array`` picture of a SearchCoverageEnv, drawn with numpy alone."""

from __future__ import annotations

import math

import numpy as np

from .config import FLOOR, OBSTACLE, TARGET, WALL

PX_PER_CELL = 32
_COLOURS = {
    "unseen": (235, 235, 235),
    "wall": (70, 70, 80),
    "seen_floor": (170, 215, 170),
    "seen_wall": (90, 120, 200),
    "seen_obstacle": (200, 160, 110),
    "target": (200, 40, 40),
    "target_point": (255, 150, 0),
    "obstacle": (120, 80, 40),
    "fov": (255, 235, 120),
    "agent": (30, 60, 220),
    "path": (120, 140, 255),
}


def _blend(img: np.ndarray, mask: np.ndarray, colour, alpha: float = 1.0) -> None:
    img[mask] = (1 - alpha) * img[mask] + alpha * np.asarray(colour, dtype=np.float64)


def render_topdown(env) -> np.ndarray:
    """(ny * 32, nx * 32, 3) uint8; +y points up, as in a plot."""
    nx, ny = env.static.shape
    ppc = PX_PER_CELL
    # World coordinates of the pixel centres.
    xs = (np.arange(nx * ppc) + 0.5) / ppc
    ys = (np.arange(ny * ppc)[::-1] + 0.5) / ppc
    X, Y = np.meshgrid(xs, ys)
    img = np.empty((ny * ppc, nx * ppc, 3), dtype=np.float64)
    img[:] = _COLOURS["unseen"]
    cx, cy = np.floor(X).astype(int), np.floor(Y).astype(int)
    vmap = env.map
    vb = vmap.cfg.background_voxel
    pts, cls, _ = vmap.export(vmap.n_voxels)
    # Observed floor voxels, as their squares.
    floor = pts[cls == FLOOR]
    if len(floor):
        grid = np.zeros((int(vmap.bg_dims[0]), int(vmap.bg_dims[1])), dtype=bool)
        ij = np.floor(floor[:, :2] / vb).astype(int)
        grid[ij[:, 0], ij[:, 1]] = True
        gi = np.minimum((X / vb).astype(int), grid.shape[0] - 1)
        gj = np.minimum((Y / vb).astype(int), grid.shape[1] - 1)
        _blend(img, grid[gi, gj], _COLOURS["seen_floor"])
    # The field of view, as a wedge out to the range.
    if env.layout is not None:
        x, y, h = env.pose
        ox, oy = x + 0.5, y + 0.5
        th = h * math.pi / 2
        dx, dy = X - ox, Y - oy
        depth = dx * math.cos(th) + dy * math.sin(th)
        lateral = -dx * math.sin(th) + dy * math.cos(th)
        half = math.tan(math.radians(env.config.sensor.fov[0]) / 2)
        s = env.config.sensor
        wedge = (depth >= s.min_range) & (depth <= s.max_range) & (np.abs(lateral) <= depth * half)
        _blend(img, wedge & ~env.static.walls[np.clip(cx, 0, nx - 1), np.clip(cy, 0, ny - 1)], _COLOURS["fov"], 0.35)
    _blend(img, env.static.walls[np.clip(cx, 0, nx - 1), np.clip(cy, 0, ny - 1)], _COLOURS["wall"])
    dot = 0.07
    for c, colour in ((WALL, "seen_wall"), (OBSTACLE, "seen_obstacle")):
        for p in pts[cls == c]:
            _blend(img, (np.abs(X - p[0]) < 0.15) & (np.abs(Y - p[1]) < 0.15), _COLOURS[colour])
    if env.layout is not None:
        r = env.config.scene.target_radius
        for tx, ty in env.layout.targets + 0.5:
            _blend(img, (X - tx) ** 2 + (Y - ty) ** 2 <= r * r, _COLOURS["target"])
        half = env.config.scene.obstacle_size / 2
        for bx, by in env.layout.obstacles + 0.5:
            _blend(img, (np.abs(X - bx) <= half) & (np.abs(Y - by) <= half), _COLOURS["obstacle"])
        for p in pts[cls == TARGET]:
            _blend(img, (X - p[0]) ** 2 + (Y - p[1]) ** 2 <= dot * dot / 2, _COLOURS["target_point"])
        path = np.array([(px + 0.5, py + 0.5) for px, py, _ in env.trajectory])
        for p in path:
            _blend(img, (X - p[0]) ** 2 + (Y - p[1]) ** 2 <= 0.06**2, _COLOURS["path"])
        # The agent: a disc with a nose along the heading.
        _blend(img, (X - ox) ** 2 + (Y - oy) ** 2 <= 0.22**2, _COLOURS["agent"])
        nose = (depth >= 0) & (depth <= 0.42) & (np.abs(lateral) <= 0.06)
        _blend(img, nose, _COLOURS["agent"])
    return img.astype(np.uint8)
