"""SearchCoverageEnv: find the targets with a moving depth camera, and cover them with points."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import (
    FLOOR,
    MAX_VOXEL_KEYS,
    OBSTACLE,
    TARGET,
    WALL,
    EnvConfig,
    MapConfig,
    MemoryConfig,
    RewardConfig,
    SceneConfig,
    SensorConfig,
)
from .contract import (
    ACTION_MASK_KEY,
    ACTION_NAMES,
    FRONTIER,
    N_ACTIONS,
    TRAIL,
    ObsLayout,
    heading_vector,
    next_pose,
    scale,
    to_normalised,
)
from .scene import SCENES, Layout, check_capacity, layout_from_options, occupancy, sample_layout, static_scene
from .sensor import DepthCamera
from .spaces import PointCloudBox
from .view import ViewModel
from .voxel_map import VoxelMap, background_keys_of_cells, fps_order


class SearchCoverageEnv(gym.Env):
    """
    ## Description
    A depth camera (the paper's Kinect: 57° x 43°, range 0.5-5 cells, 640 x 380 rays) moves on
    the grid of a walled room. Its goal is to find the target cylinders and cover them with
    points, as fast as possible. It sees only the labelled point cloud gathered so far and its
    own pose. Each scan is voxel-filtered into the map: 0.88 cells for walls, floor and
    clutter, 0.22 cells for targets (Rosynski, Pop and Buşoniu, ICSTCC 2023).

    ## Action Space
    ``Discrete(6)``, in the agent's frame:

    | action | name       | effect                                   |
    |--------|------------|------------------------------------------|
    | 0      | forward    | one cell along the heading               |
    | 1      | backward   | one cell against the heading             |
    | 2      | left       | one cell to the left                     |
    | 3      | right      | one cell to the right                    |
    | 4      | rotate_cw  | turn 90° clockwise                       |
    | 5      | rotate_ccw | turn 90° counter-clockwise               |

    A move into a wall, a target or a clutter box is illegal. ``action_masks()`` says which
    actions are legal now; ``peek(a)`` says what reward ``a`` would give now.

    ## Observation Space
    ``Box(-1, 1, (1 + max_points, C), float32)``, the layout of :class:`search_coverage_envs.contract.ObsLayout`
    (a :class:`search_coverage_envs.spaces.PointCloudBox`, which carries that layout).
    The paper's observation has C = 11 channels:
    ``x, y, z, cos, sin, is_agent, is_wall, is_floor, is_target, is_obstacle, valid``.

    - Row 0 is the agent: its position (at sensor height), its heading as cos/sin.
    - Rows 1.. are the map's points with ``cos = sin = 0``, a one-hot class and ``valid = 1``,
      in farthest-point order starting from the agent row: the first S rows of the
      observation are an FPS sample of size S.
    - The remaining rows are padding, all zero.

    Coordinates are centred on the grid and divided by half its longer side:
    ``x' = (x - nx/2) / s``, ``y' = (y - ny/2) / s``, ``z' = z / s`` with ``s = max(nx, ny) / 2``.

    Episode memory (off by default), each option a new channel:

    - ``trail=True``: the cells visited in this episode become points of class ``trail`` at
      floor level (the cell centre), channel ``is_trail``, with the channel ``visits`` set to
      their recency, ``trail_decay ** (steps since the last visit)`` (1 = the current cell).
      The newest ``trail_points`` visits are kept; their rows are reserved, and the map fills
      the rest with its own drop order (walls, then clutter, floor, targets, newest first).
    - ``time_feature=True``: the agent row's ``time_left`` is ``1 - t / T`` (Pardo et al. 2018),
      T = ``time_horizon``, else the env's own ``max_episode_steps``.
    - ``frontier=True``: the edge of what the agent has seen, from its own map only (never the
      scene). On the map's background voxel columns (0.88 cells), a column is *known* once any
      point (wall, floor, target, clutter) has fallen in it; the unknown columns next to (4-
      neighbours of) a column of observed floor become points of class ``frontier`` at floor
      level, their column's centre, channel ``is_frontier``. The ``frontier_points`` nearest the
      agent are kept, in rows reserved as the trail's are.

    ## Rewards
    ``r_t = target_weight * (|T_{t+1}| - |T_t|) + floor_weight * (|F_{t+1}| - |F_t|)``: new
    target voxels plus new floor voxels (both weights 1, as in the paper). An illegal move
    gives ``collision_reward`` (default 0: the paper's C51 support starts at 0, so the lost
    future reward is the penalty).

    ## Starting State
    Targets (and clutter) on distinct random cells that are not next to a wall, the free cells
    connected, and a random legal pose. The first scan is taken at reset and not rewarded.
    ``reset(options={"targets": [(x, y), ...], "obstacles": [...], "pose": (x, y, h)})``
    fixes any part of the layout.

    ## Episode End
    - Termination: an illegal move (the pose does not change).
    - Truncation: after ``max_episode_steps`` steps (65 for training, the paper's episodes).
      The registered ids leave the limit to gymnasium's TimeLimit (65 by default), because
      ``gym.make(id, max_episode_steps=100)`` keeps that argument for the wrapper and never
      passes it to the env; a directly built env truncates itself (``None``: never).

    ## Heights
    The paper gives none; chosen here: walls 0.85 cells (one 0.88 background voxel layer),
    cylinders 3.3 cells tall and 0.4 across (as in the paper), the sensor level at 1.6 cells
    (it sees the floor from 4.06 cells out, the top of a cylinder from 5). Full-coverage
    counts are in ``docs/results.md`` (``scripts/calibrate.py``). Heights above half the
    grid's longer side are refused: their points would fall outside the observation's box.

    ## Speed
    The static view of each grid pose (walls and floor never move) is cast once per process
    and kept in ``search_coverage_envs.view.STATIC_VIEWS`` (one table per scene and sensor configuration, at
    most 8 tables). Per step only the rays in the image rectangles of the objects are cast,
    and the static hits they hide are taken back out, so the result is exactly the full cast.
    With ``depth_noise`` or ``dropout`` every ray is cast every step.

    ## Registered Configurations
    - ``SearchCoverage-v0``: the paper's 13 x 13 room with 2 targets.
    - ``SearchCoverage-MultiRoom-v0``: four 7 x 7 rooms joined by doorways (17 x 17), 3
      targets, 1024 points.
    - ``SearchCoverage-Clutter-v0``: the paper's room with 3 clutter boxes that block and
      occlude and earn nothing.

    ## Info
    ``targets_found``, ``floor_found``, ``walls_found``, ``obstacles_found`` (voxel counts),
    ``n_points`` (exported rows), ``dropped_points``, ``collided``, ``pose``,
    ``first_target_step`` (the step of the first target voxel, -1 before it) and
    ``action_mask`` (int8 (6,), the legal actions of the returned observation).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        scene: str = SceneConfig.name,
        n_targets: int = SceneConfig.n_targets,
        n_obstacles: int | None = None,
        sensor_resolution: tuple[int, int] = SensorConfig.resolution,
        sensor_fov: tuple[float, float] = SensorConfig.fov,
        sensor_min_range: float = SensorConfig.min_range,
        sensor_max_range: float = SensorConfig.max_range,
        sensor_height: float = SensorConfig.height,
        sensor_pitch: float = SensorConfig.pitch,
        depth_noise: float = SensorConfig.depth_noise,
        dropout: float = SensorConfig.dropout,
        target_height: float = SceneConfig.target_height,
        wall_height: float = SceneConfig.wall_height,
        background_voxel: float = MapConfig.background_voxel,
        target_voxel: float = MapConfig.target_voxel,
        max_points: int = MapConfig.max_points,
        max_episode_steps: int | None = EnvConfig.max_episode_steps,
        collision_reward: float = RewardConfig.collision_reward,
        trail: bool = MemoryConfig.trail,
        trail_decay: float = MemoryConfig.trail_decay,
        trail_points: int = MemoryConfig.trail_points,
        time_feature: bool = MemoryConfig.time_feature,
        time_horizon: int | None = MemoryConfig.time_horizon,
        frontier: bool = MemoryConfig.frontier,
        frontier_points: int = MemoryConfig.frontier_points,
        render_mode: str | None = None,
    ) -> None:
        if n_obstacles is None:
            geometry = SCENES.get(scene)  # an unknown name is refused by SceneConfig below
            n_obstacles = geometry.obstacles if geometry is not None else 0
        self.config = EnvConfig(
            scene=SceneConfig(
                name=scene,
                n_targets=n_targets,
                n_obstacles=n_obstacles,
                target_height=target_height,
                wall_height=wall_height,
            ),
            sensor=SensorConfig(
                fov=sensor_fov,
                resolution=sensor_resolution,
                min_range=sensor_min_range,
                max_range=sensor_max_range,
                height=sensor_height,
                pitch=sensor_pitch,
                depth_noise=depth_noise,
                dropout=dropout,
            ),
            map=MapConfig(background_voxel=background_voxel, target_voxel=target_voxel, max_points=max_points),
            reward=RewardConfig(collision_reward=collision_reward),
            memory=MemoryConfig(trail=trail, trail_decay=trail_decay, trail_points=trail_points,
                                time_feature=time_feature, time_horizon=time_horizon, frontier=frontier,
                                frontier_points=frontier_points),
            max_episode_steps=max_episode_steps,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        self.static = static_scene(cfg.scene)
        check_capacity(self.static, cfg.scene)
        nx, ny = self.static.shape
        z_top = max(cfg.scene.wall_height, cfg.scene.target_height, cfg.scene.obstacle_height, cfg.sensor.height)
        # Coordinates are divided by half the grid's longer side: a height above it would put
        # points outside the observation's Box [-1, 1].
        half = scale((nx, ny))
        for name, value in (("sensor_height", cfg.sensor.height), ("target_height", cfg.scene.target_height),
                            ("wall_height", cfg.scene.wall_height)):
            if value > half:
                raise ValueError(f"{name}={value!r} is above {half} cells, half the longer side of scene {scene!r}: "
                                 "its points would fall outside the observation's [-1, 1] box")
        self._check_sensor_can_see(nx, ny)
        n_keys = VoxelMap.key_count((nx, ny, z_top), cfg.map)
        if n_keys > MAX_VOXEL_KEYS:
            raise ValueError(f"background_voxel={background_voxel!r} / target_voxel={target_voxel!r} make {n_keys:,} "
                             f"voxel cells for scene {scene!r}; at most {MAX_VOXEL_KEYS:,}: use larger voxels")
        self.map = VoxelMap((nx, ny, z_top), cfg.map)
        floor_cells = np.argwhere(~self.static.walls)
        n_floor = len(background_keys_of_cells(self.map, floor_cells, FLOOR))
        mem = cfg.memory
        reserves = {name: n for name, n, on in (("trail", mem.trail_points, mem.trail),
                                                 ("frontier", mem.frontier_points, mem.frontier)) if on}
        if max_points - sum(reserves.values()) < n_floor:
            raise ValueError(
                f"max_points={max_points} is too small for scene {scene!r}: its floor alone has {n_floor} "
                f"voxels of {background_voxel} cells"
                + "".join(f", and the {name} reserves {n} rows" for name, n in reserves.items())
            )
        self.layout_spec = ObsLayout(trail=mem.trail, time_feature=mem.time_feature, frontier=mem.frontier)
        self.camera = DepthCamera(cfg.sensor)
        self.view = ViewModel(self.camera, self.static, cfg.scene, self.map)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = PointCloudBox(self.layout_spec, 1 + max_points)
        self._layout: Layout | None = None
        self._blocked = self.static.walls
        self._pose = (1, 1, 0)
        self._t = 0
        self._done = True
        self._scan_seed = 0
        self._first_target_step = -1
        self._last_export: tuple | None = None  # see _export
        self._peek_memo: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._visits: dict[tuple[int, int], int] = {}  # cell -> step of its last visit (trail)
        self.trajectory: list[tuple[int, int, int]] = []

    def _check_sensor_can_see(self, nx: int, ny: int) -> None:
        """Refuse sensors that can never return a point in this scene."""
        s, sc = self.config.sensor, self.config.scene
        diagonal = float(np.hypot(nx, ny))
        if s.min_range >= diagonal:
            raise ValueError(f"sensor_min_range={s.min_range!r} is beyond the scene's diagonal ({diagonal:.1f} cells): "
                             "the sensor could never see a point")
        lowest = s.pitch + s.fov[1] / 2  # [deg] below the horizon, of the lowest ray
        if lowest <= 0 and s.height >= max(sc.wall_height, sc.target_height, sc.obstacle_height):
            raise ValueError(f"sensor_pitch={s.pitch!r} with sensor_fov={s.fov!r} points every ray level or up, from "
                             f"sensor_height={s.height!r}, above every wall and object: the sensor could never see a point")

    # ----------------------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        layout = sample_layout(self.static, self.config.scene, self.np_random)
        if options:
            layout = layout_from_options(self.static, self.config.scene, options, layout)
        self._layout = layout
        self._blocked = occupancy(self.static, layout.targets, layout.obstacles)
        self.view.set_layout(layout)
        self.map.clear()
        self._peek_memo = {}  # scans of the last layout
        self._pose = layout.pose
        self._t = 0
        self._done = False
        self._first_target_step = -1
        self.trajectory = [self._pose]
        self._visits = {self._pose[:2]: 0}
        self._scan_seed = int(self.np_random.integers(2**63))
        self._scan_into_map(self._pose)
        if self.map.counts[TARGET] > 0:
            self._first_target_step = 0
        return self._observation(), self._info(collided=False)

    def step(self, action):
        a = self._check_action(action)
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        self._t += 1
        pose = self._next_pose(a)
        collided = pose is None
        if collided:
            reward = float(self.config.reward.collision_reward)
            terminated = True
        else:
            self._pose = pose
            self.trajectory.append(pose)
            self._visits[pose[:2]] = self._t
            reward = self._reward(self._scan_into_map(pose))
            terminated = False
            if self._first_target_step < 0 and self.map.counts[TARGET] > 0:
                self._first_target_step = self._t
        limit = self.config.max_episode_steps
        truncated = not terminated and limit is not None and self._t >= limit
        self._done = terminated or truncated
        return self._observation(), reward, terminated, truncated, self._info(collided=collided)

    def action_masks(self) -> np.ndarray:
        """(6,) bool, True where the action is legal now."""
        self._require_reset("action_masks")
        return np.array([self._next_pose(a) is not None for a in range(N_ACTIONS)], dtype=bool)

    def peek(self, action) -> float:
        """The reward that ``step(action)`` would return now, changing nothing."""
        a = self._check_action(action)
        self._require_reset("peek")
        pose = self._next_pose(a)
        if pose is None:
            return float(self.config.reward.collision_reward)
        return self._reward(self.map.class_counts(self.map.new_keys(self._peek_scan(pose))))

    def _peek_scan(self, pose) -> np.ndarray:
        return self._scan(pose)[0]

    def _scan(self, pose) -> tuple[np.ndarray, np.ndarray]:
        # A pose's scan depends on the layout and, with noise, on the step's scan seed, not on
        # the map: memoised for the layout (noiseless) or until the next step (noisy). Look-ahead
        # over many paths and the six peeks of each step then scan each pose once, and the step
        # that follows a peek reuses the peeked scan.
        scan = self._peek_memo.get(pose)
        if scan is None:
            scan = self._peek_memo[pose] = self.view.scan(pose, self._scan_rng())
        return scan

    def peek_path(self, actions) -> float:
        """The total reward that ``step``-ing through ``actions`` would return, changing nothing.

        Voxels seen twice along the path count once; an illegal action ends the path with
        ``collision_reward``, as it would end the episode. This is the look-ahead oracle's power.
        """
        self._require_reset("peek_path")
        acts = [self._check_action(a) for a in actions]
        saved = self._pose
        seen: set[int] = set()
        total = 0.0
        try:
            for a in acts:
                pose = self._next_pose(a)
                if pose is None:
                    total += float(self.config.reward.collision_reward)
                    break
                self._pose = pose
                new = self.map.new_keys(self._peek_scan(pose))
                new = new[~np.isin(new, np.fromiter(seen, np.int64, len(seen)))] if seen else new
                seen.update(new.tolist())
                total += self._reward(self.map.class_counts(new))
        finally:
            self._pose = saved
        return total

    @property
    def observation_options(self) -> dict[str, Any]:
        """The constructor arguments that shape the observation (the memory options and
        ``max_points``), as plain JSON values: an agent records them with its saved model, so it
        is played later in an env that gives the observations it was trained on."""
        return {**dataclasses.asdict(self.config.memory), "max_points": self.config.map.max_points}

    @property
    def pose(self) -> tuple[int, int, int]:
        """The agent's cell and heading (0..3, quarter turns counter-clockwise from +x)."""
        return self._pose

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(nx, ny) cells of the scene; with the observation's scale s = max(nx, ny) / 2."""
        return self.static.shape

    @property
    def layout(self) -> Layout | None:
        return self._layout

    # ----------------------------------------------------------------------------- internals
    def _check_action(self, action) -> int:
        try:
            arr = np.asarray(action)
            ok = arr.size == 1 and np.issubdtype(arr.dtype, np.integer)
            a = int(arr.reshape(()))
        except (TypeError, ValueError):
            ok = False
        if not ok or not 0 <= a < N_ACTIONS:
            raise ValueError(f"action must be an integer in [0, {N_ACTIONS}) ({', '.join(ACTION_NAMES)}), got {action!r}")
        return a

    def _require_reset(self, what: str) -> None:
        if self._layout is None:
            raise RuntimeError(f"{what}() needs a layout: call reset() first")

    def _next_pose(self, a: int) -> tuple[int, int, int] | None:
        pose = next_pose(self._pose, a)
        u, v = pose[:2]
        nx, ny = self._blocked.shape
        if not (0 <= u < nx and 0 <= v < ny) or self._blocked[u, v]:
            return None
        return pose

    def _scan_rng(self) -> np.random.Generator | None:
        # Noise is drawn from a per-scan seed so that peek(a) and step(a) see the same scan.
        return np.random.default_rng(self._scan_seed) if self.config.sensor.noisy else None

    def _scan_into_map(self, pose) -> np.ndarray:
        keys, reps = self._scan(pose)
        self._scan_seed = int(self.np_random.integers(2**63))
        if self.config.sensor.noisy:  # the next step's scans draw new noise
            self._peek_memo = {}
        self._last_export = None
        return self.map.insert(keys, reps)

    def _reward(self, gained: np.ndarray) -> float:
        r = self.config.reward
        return float(r.target_weight * gained[TARGET] + r.floor_weight * gained[FLOOR])

    def _agent_xyz(self) -> np.ndarray:
        x, y, _ = self._pose
        return to_normalised((x + 0.5, y + 0.5, self.config.sensor.height), self.grid_shape)

    def _trail_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The most recent visited cells (at most ``trail_points``): floor-level points (n, 3)
        in world cells, and their recency decay ** (steps since the last visit)."""
        mem = self.config.memory
        if not mem.trail:
            return np.zeros((0, 3)), np.zeros(0)
        recent = sorted(self._visits.items(), key=lambda kv: -kv[1])[: mem.trail_points]
        cells = np.array([c for c, _ in recent], dtype=np.float64).reshape(-1, 2)
        age = self._t - np.array([t for _, t in recent], dtype=np.float64)
        pts = np.concatenate([cells + 0.5, np.zeros((len(cells), 1))], axis=1)
        return pts, mem.trail_decay**age

    def _frontier_rows(self) -> np.ndarray:
        """The unknown background voxel columns next to observed floor, nearest the agent first
        (at most ``frontier_points``): floor-level points (n, 3) in world cells at the columns'
        centres. Read from the map alone (what the agent has seen)."""
        mem = self.config.memory
        if not mem.frontier:
            return np.zeros((0, 3))
        m = self.map
        size, dims = m.cfg.background_voxel, m.bg_dims[:2]
        keys = m.order
        col = np.minimum(np.floor(np.maximum(m.rep[keys, :2], 0.0) / size).astype(np.int64), dims - 1)
        known = np.zeros(dims, dtype=bool)
        known[col[:, 0], col[:, 1]] = True
        floor = np.zeros(dims, dtype=bool)
        is_floor = m.key_class(keys) == FLOOR
        floor[col[is_floor, 0], col[is_floor, 1]] = True
        near = np.zeros(dims, dtype=bool)
        near[1:] |= floor[:-1]
        near[:-1] |= floor[1:]
        near[:, 1:] |= floor[:, :-1]
        near[:, :-1] |= floor[:, 1:]
        xy = (np.argwhere(near & ~known) + 0.5) * size
        if len(xy) > mem.frontier_points:
            agent = np.array(self._pose[:2], dtype=np.float64) + 0.5
            xy = xy[np.argsort(((xy - agent) ** 2).sum(1), kind="stable")[: mem.frontier_points]]
        return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)

    def _export(self):
        if self._last_export is None:
            trail_pts, recency = self._trail_rows()
            front = self._frontier_rows()
            # The trail's and the frontier's rows are reserved first: the map keeps its own drop
            # order in the rest.
            pts, cls, dropped = self.map.export(self.config.map.max_points - len(trail_pts) - len(front))
            self._last_export = (pts, cls, dropped, trail_pts, recency, front)
        return self._last_export

    def _time_left(self) -> float:
        mem = self.config.memory
        horizon = mem.time_horizon if mem.time_horizon is not None else self.config.max_episode_steps
        return float(np.clip(1.0 - self._t / horizon, 0.0, 1.0))

    def _observation(self) -> np.ndarray:
        lay = self.layout_spec
        pts, cls, _, trail_pts, recency, front = self._export()
        n_map, n_trail = len(pts), len(trail_pts)
        n = n_map + n_trail + len(front)
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        xyz = np.empty((n + 1, 3), dtype=np.float32)
        xyz[0] = self._agent_xyz()
        xyz[1 : n_map + 1] = to_normalised(pts, self.grid_shape)
        xyz[n_map + 1 : n_map + n_trail + 1] = to_normalised(trail_pts, self.grid_shape)
        xyz[n_map + n_trail + 1 :] = to_normalised(front, self.grid_shape)
        # A noisy ray (depth_noise) can land past a wall or below the floor: the observation keeps
        # such points on the Box's boundary, so what the agent acts on is what the replay stores.
        np.clip(xyz, -1.0, 1.0, out=xyz)
        order = fps_order(xyz)  # order[0] == 0, the agent
        obs[: n + 1, lay.xyz] = xyz[order]
        obs[0, lay.heading] = heading_vector(self._pose[2])
        obs[0, lay.index("is_agent")] = 1.0
        if lay.time_feature:
            obs[0, lay.index("time_left")] = self._time_left()
        rows = order[1:] - 1  # source row of each point: map rows first, then the trail's, the frontier's
        all_cls = np.concatenate([cls, np.full(n_trail, TRAIL), np.full(len(front), FRONTIER)]).astype(np.int64)
        obs[1 + np.arange(n), lay.class_columns[all_cls[rows]]] = 1.0
        if lay.trail:
            obs[1 + np.arange(n), lay.index("visits")] = np.concatenate([np.zeros(n_map), recency,
                                                                         np.zeros(len(front))])[rows]
        obs[: n + 1, lay.valid] = 1.0
        return obs

    def _info(self, collided: bool) -> dict[str, Any]:
        pts, _, dropped, trail_pts, _, front = self._export()
        c = self.map.counts
        return {
            "targets_found": int(c[TARGET]),
            "floor_found": int(c[FLOOR]),
            "walls_found": int(c[WALL]),
            "obstacles_found": int(c[OBSTACLE]),
            "n_points": len(pts) + len(trail_pts) + len(front),
            "dropped_points": int(dropped),
            "collided": bool(collided),
            "pose": tuple(int(v) for v in self._pose),
            "first_target_step": int(self._first_target_step),
            # Gymnasium's convention (Taxi): the legal actions of the observation returned with
            # this info, so the mask of a final observation survives a VecEnv's auto-reset.
            ACTION_MASK_KEY: self.action_masks().astype(np.int8),
        }

    # ----------------------------------------------------------------------------- render
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from .render import render_topdown

        return render_topdown(self)
