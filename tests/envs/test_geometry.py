"""Geometry against independent references: Open3D's ray caster and voxel filter."""

import numpy as np
import pytest
from conftest import import_open3d

from search_coverage_envs.config import FLOOR, OBSTACLE, TARGET, WALL, MapConfig
from search_coverage_envs.search_coverage import SearchCoverageEnv
from search_coverage_envs.sensor import cast_static
from search_coverage_envs.voxel_map import VoxelMap

o3d = import_open3d()

RES = (160, 96)


def _open3d_scene(env):
    """The env's current layout as triangle meshes, and the class of each geometry id."""
    scene = o3d.t.geometry.RaycastingScene()
    classes = {}

    def add(mesh, cls):
        gid = scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        classes[gid] = cls

    nx, ny = env.static.shape
    floor = o3d.geometry.TriangleMesh.create_box(nx, ny, 0.01).translate((0, 0, -0.01))
    add(floor, FLOOR)
    h = env.config.scene.wall_height
    for x0, y0, x1, y1 in env.static.wall_boxes:
        add(o3d.geometry.TriangleMesh.create_box(x1 - x0, y1 - y0, h).translate((x0, y0, 0)), WALL)
    sc = env.config.scene
    for cx, cy in env.layout.targets + 0.5:
        cyl = o3d.geometry.TriangleMesh.create_cylinder(sc.target_radius, sc.target_height, resolution=512, split=1)
        add(cyl.translate((cx, cy, sc.target_height / 2)), TARGET)
    for bx, by in env.layout.obstacles + 0.5:
        s = sc.obstacle_size
        add(o3d.geometry.TriangleMesh.create_box(s, s, sc.obstacle_height).translate((bx - s / 2, by - s / 2, 0)),
            OBSTACLE)
    return scene, classes


def _cast_both(env, pose):
    x, y, h = pose
    origin = env.camera.origin(x, y)
    dirs = env.camera.dirs[h]
    t_st, c_st, t_dy, c_dy = env.view._cast(origin, dirs)
    t = np.minimum(t_st, t_dy)
    cls = np.where(t_dy < t_st, c_dy, c_st)
    scene, classes = _open3d_scene(env)
    rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], 1).astype(np.float32)
    ans = scene.cast_rays(o3d.core.Tensor(rays))
    t_o3d = ans["t_hit"].numpy().astype(np.float64)
    gid = ans["geometry_ids"].numpy()
    c_o3d = np.array([classes.get(int(g), -1) for g in range(max(classes) + 1)] + [-1])[
        np.where(np.isfinite(t_o3d), gid, max(classes) + 1)
    ]
    return origin, dirs, t, cls, t_o3d, c_o3d


POSES = [(2, 2, 0), (6, 6, 1), (10, 3, 2), (4, 9, 3), (1, 11, 0), (11, 11, 2)]


@pytest.mark.parametrize("scene", ["one_room", "clutter", "multi_room"])
def test_depths_match_open3d(scene):
    env = SearchCoverageEnv(scene=scene, sensor_resolution=RES, max_points=1024)
    n_cyl = 0
    for seed, pose in enumerate(POSES):
        env.reset(seed=seed)
        if env._blocked[pose[0], pose[1]]:
            continue
        env.reset(seed=seed, options={"pose": pose})
        _, _, t, cls, t_o3d, c_o3d = _cast_both(env, pose)
        both = np.isfinite(t) & np.isfinite(t_o3d) & (t < 20)
        same = both & (cls == c_o3d)
        # Classes agree except on rays grazing an edge.
        assert same.sum() >= 0.995 * both.sum()
        flat = same & ((cls == WALL) | (cls == FLOOR) | (cls == OBSTACLE))
        np.testing.assert_allclose(t[flat], t_o3d[flat], atol=1e-4, rtol=0)
        cyl = same & (cls == TARGET)
        n_cyl += cyl.sum()
        if cyl.any():
            # A 512-gon inscribed in the circle: depth error up to r (1 - cos(pi/512)) / cos(incidence).
            err = np.abs(t[cyl] - t_o3d[cyl])
            assert np.quantile(err, 0.99) < 1e-3 and err.max() < 5e-2
    if scene != "multi_room":
        assert n_cyl > 100, "the poses should see some targets"


def test_voxel_sets_match_open3d():
    env = SearchCoverageEnv(sensor_resolution=RES)
    agree, total = 0, 0
    for seed, pose in enumerate(POSES):
        env.reset(seed=seed, options={"pose": pose, "targets": [(5, 5), (8, 4)]})
        origin, dirs, _, _, t_o3d, c_o3d = _cast_both(env, pose)
        s = env.config.sensor
        ok = (t_o3d >= s.min_range) & (t_o3d <= s.max_range) & (c_o3d >= 0)
        pts = origin + t_o3d[ok, None] * dirs[ok]
        ref = set(np.unique(env.map.keys(pts, c_o3d[ok])).tolist())
        ours = set(env.view.scan(pose)[0].tolist())
        agree += len(ref & ours)
        total += len(ref | ours)
    assert agree >= 0.99 * total


def test_voxel_filter_matches_open3d_voxel_down_sample(rng):
    vmap = VoxelMap((13, 13, 4), MapConfig())
    for cls, size in ((FLOOR, 0.88), (TARGET, 0.22)):
        pts = rng.uniform([0.0, 0.0, 0.0], [13.0, 13.0, 3.9], size=(20000, 3))
        keys = np.unique(vmap.keys(pts, np.full(len(pts), cls)))
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        down, _, _ = pc.voxel_down_sample_and_trace(size, np.zeros(3), np.array([13.0, 13.0, 4.0]))
        # Each output point is a voxel's mean, so it lies in that voxel.
        ref = np.unique(vmap.keys(np.asarray(down.points), np.full(len(down.points), cls)))
        np.testing.assert_array_equal(keys, ref)


def test_floor_hits_below_zero_stay_in_layer_zero():
    """Regression: a floor hit computed as z = -2e-16 fell into voxel layer -1."""
    vmap = VoxelMap((13, 13, 4), MapConfig())
    k = vmap.keys(np.array([[3.3, 4.4, -2e-16], [3.3, 4.4, 0.0], [3.3, 4.4, 0.5]]), np.full(3, FLOOR))
    assert k[0] == k[1] == k[2]


def test_floor_hits_of_the_camera_are_at_z_zero_layer():
    env = SearchCoverageEnv(sensor_resolution=RES)
    env.reset(seed=0, options={"pose": (6, 1, 1)})
    origin, dirs = env.camera.origin(6, 1), env.camera.dirs[1]
    t, cls = cast_static(origin, dirs, env.view.extent, env.view.wall_lo, env.view.wall_hi)
    hit = cls == FLOOR
    z = origin[2] + t[hit] * dirs[hit, 2]
    assert hit.any() and np.abs(z).max() < 1e-9
    iz = (np.asarray(env.map.keys(origin + t[hit, None] * dirs[hit], cls[hit])) % env.map.bg_dims[2])
    assert (iz == 0).all()


@pytest.mark.parametrize("kwargs", [{}, {"scene": "clutter"}, {"sensor_height": 4.5},
                                    {"scene": "multi_room", "n_targets": 4, "max_points": 1024}])
def test_cached_fast_scan_equals_full_cast(kwargs):
    env = SearchCoverageEnv(sensor_resolution=RES, **kwargs)
    for seed in range(3):
        env.reset(seed=seed)
        free = np.argwhere(~env._blocked)
        for x, y in free[np.random.default_rng(seed).choice(len(free), 12, replace=False)]:
            for h in range(4):
                k1, r1 = env.view.scan((int(x), int(y), h))
                k2, r2 = env.view.scan_exact((int(x), int(y), h))
                o1, o2 = np.argsort(k1), np.argsort(k2)
                np.testing.assert_array_equal(k1[o1], k2[o2])
                np.testing.assert_allclose(r1[o1], r2[o2], atol=1e-9)


def test_export_drops_walls_first_and_counts_them():
    vmap = VoxelMap((13, 13, 4), MapConfig(max_points=5))
    pts = np.array([[1, 1, 0.1], [2, 2, 0.1], [3, 3, 0.1], [4, 4, 0.1], [5, 5, 0.1], [6, 6, 0.1], [7, 7, 0.1]], float)
    cls = np.array([WALL, FLOOR, TARGET, WALL, FLOOR, WALL, OBSTACLE])
    keys = vmap.keys(pts, cls)
    vmap.insert(keys, pts)
    out, out_cls, dropped = vmap.export()
    assert dropped == 2 and len(out) == 5
    # Two of the three walls go, the newest first; counts keep everything.
    assert sorted(out_cls.tolist()) == sorted([WALL, FLOOR, TARGET, FLOOR, OBSTACLE])
    np.testing.assert_array_equal(out[out_cls == WALL][0], pts[0])
    assert vmap.counts[WALL] == 3
