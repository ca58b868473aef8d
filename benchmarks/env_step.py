"""Env steps per second at 640 x 380 with 2 targets: ours against an Open3D step, same run.

Ours is the full ``SearchCoverageEnv.step`` (scan, voxel update, FPS-ordered observation),
after the per-pose static views are cached (the warm-up is timed and printed too). The
reference is the same step done the usual way: cast every ray with Open3D's
``RaycastingScene``, cut the range, voxel-filter each class group with Open3D, and update a
dense occupancy grid. Both follow the same random legal action sequence.

    python benchmarks/env_step.py [--steps 400] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _report import emit

from search_coverage_envs.config import FLOOR, OBSTACLE, TARGET, WALL
from search_coverage_envs.search_coverage import SearchCoverageEnv


def _actions(env: SearchCoverageEnv, n: int, seed: int) -> list[tuple[int, list[int]]]:
    """A replayable sequence of (episode seed, legal actions)."""
    rng = np.random.default_rng(seed)
    out, ep, acts = [], 0, []
    env.reset(seed=ep)
    for _ in range(n):
        a = int(rng.choice(np.flatnonzero(env.action_masks())))
        acts.append(a)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            out.append((ep, acts))
            ep, acts = ep + 1, []
            env.reset(seed=ep)
    out.append((ep, acts))
    return out


def time_ours(env, plan) -> float:
    n = 0
    t0 = time.perf_counter()
    for ep, acts in plan:
        env.reset(seed=ep)
        for a in acts:
            env.step(a)
            n += 1
    return n / (time.perf_counter() - t0)


class Open3DStep:
    """The reference step: Open3D casts all rays, Open3D voxel filters, dense grid update."""

    def __init__(self, env: SearchCoverageEnv) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.env = env

    def reset(self, env) -> None:
        o3d = self.o3d
        scene = o3d.t.geometry.RaycastingScene()
        self.cls = {}
        nx, ny = env.static.shape
        sc = env.config.scene

        def add(mesh, c):
            self.cls[scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))] = c

        add(o3d.geometry.TriangleMesh.create_box(nx, ny, 0.01).translate((0, 0, -0.01)), FLOOR)
        for x0, y0, x1, y1 in env.static.wall_boxes:
            add(o3d.geometry.TriangleMesh.create_box(x1 - x0, y1 - y0, sc.wall_height).translate((x0, y0, 0)), WALL)
        for cx, cy in env.layout.targets + 0.5:
            cyl = o3d.geometry.TriangleMesh.create_cylinder(sc.target_radius, sc.target_height, 64)
            add(cyl.translate((cx, cy, sc.target_height / 2)), TARGET)
        self.scene = scene
        self.lut = np.array([self.cls.get(g, -1) for g in range(max(self.cls) + 1)] + [-1])
        self.seen = np.zeros(env.map.n_keys, dtype=bool)

    def step(self, pose) -> int:
        o3d, env = self.o3d, self.env
        x, y, h = pose
        origin = env.camera.origin(x, y)
        dirs = env.camera.dirs[h]
        rays = np.empty((len(dirs), 6), dtype=np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy()
        gid = ans["geometry_ids"].numpy()
        s = env.config.sensor
        ok = (t >= s.min_range) & (t <= s.max_range)
        cls = self.lut[np.where(ok, gid, len(self.lut) - 1)][ok]
        pts = origin + t[ok, None].astype(np.float64) * dirs[ok]
        gained = 0
        for group, size in (((WALL, FLOOR, OBSTACLE), env.config.map.background_voxel),
                            ((TARGET,), env.config.map.target_voxel)):
            for c in group:
                sel = cls == c
                if not sel.any():
                    continue
                pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[sel]))
                down = np.asarray(pc.voxel_down_sample(size).points)
                keys = env.map.keys(down, np.full(len(down), c))
                new = keys[~self.seen[keys]]
                self.seen[new] = True
                gained += len(new)
        return gained


def time_open3d(ref: Open3DStep, env, plan) -> float:
    n = 0
    elapsed = 0.0
    for ep, acts in plan:
        env.reset(seed=ep)
        ref.reset(env)
        for a in acts:
            env.step(a)  # only to follow the same poses; not timed
            t0 = time.perf_counter()
            ref.step(env.pose)
            elapsed += time.perf_counter() - t0
            n += 1
    return n / elapsed


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    env = SearchCoverageEnv()
    env.reset(seed=0)
    t0 = time.perf_counter()
    nx, ny = env.static.shape
    for x, y in np.argwhere(~env.static.walls):
        for h in range(4):
            env.view._static_view((int(x), int(y), h))
    warm = time.perf_counter() - t0
    plan = _actions(env, args.steps, seed=0)
    ref = Open3DStep(env)
    ours, theirs = [], []
    for _ in range(args.repeats):
        ours.append(time_ours(env, plan))
        theirs.append(time_open3d(ref, env, plan[:3]))
    o, t = float(np.median(ours)), float(np.median(theirs))
    res = {
        "resolution": list(env.config.sensor.resolution),
        "static_view_warmup_s": round(warm, 2),
        "ours_steps_per_s_median": round(o, 1),
        "open3d_steps_per_s_median": round(t, 1),
        "ratio": round(o / t, 1),
        "ours_runs": [round(v, 1) for v in ours],
        "open3d_runs": [round(v, 1) for v in theirs],
    }
    emit(res, args.json)


if __name__ == "__main__":
    main()
