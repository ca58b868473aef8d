"""Classic baselines, each with SB3's ``predict``, so the evaluation treats them like models.

Each is built on the env it acts in (a gymnasium env, wrapped or not) and uses only the env's
public API: ``action_masks()``, ``peek(a)`` / ``peek_path(actions)`` (the oracles), ``pose``,
``grid_shape`` and the observation.

- ``GreedyOracle``: the paper's baseline; the legal action with the highest ``peek``. Ties go to
  the lowest action index (forward, backward, left, right, rotate cw, rotate ccw).
- ``RandomLegal``: uniform over the legal actions.
- ``Lookahead(k)``: the best k-step action sequence by ``peek_path`` (an upper reference);
  sequences that revisit a pose are pruned; ties go to the higher immediate reward, then to
  the lowest index. ``Lookahead(1)`` is greedy.
- ``Frontier``: no oracle. Walks (BFS over poses on the cells it believes free) to the
  nearest pose, not yet tried, from which an unobserved floor cell lies in view with a clear
  line of sight over the occupancy observed so far.
- ``Lawnmower``: no oracle. A boustrophedon sweep of waypoints, each reached by BFS and
  faced along the sweep.
- ``greedy-seen`` and ``lookahead-K-seen``: the same rules with the oracle's knowledge cut down
  to what the observation shows. Their peeks go to a twin of the env whose scene holds the room
  (the same in every layout of a scene) and only the objects of which the observation holds a
  point; the twin follows the env's trajectory, so its map is the one those poses would have
  built in that scene. Unseen targets bring nothing, unseen obstacles hide nothing. A reference
  for an agent that only sees its observation: how much of greedy's lead rests on knowing where
  the unseen targets are. The masks stay the env's.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections import deque
from collections.abc import Callable

import numpy as np

from search_coverage_envs.contract import FLOOR, HEADING_STEPS, MOVES, OBSTACLE, TARGET, WALL, Action, ObsLayout, next_pose

from .masks import env_masks

ROTATE_CCW = Action.ROTATE_CCW


def _attr(env, name):
    return env.get_wrapper_attr(name)


class Baseline:
    """Common ``predict``; subclasses give ``act(obs) -> int``.

    :param env: the env it plays (read through its wrappers: masks, ``peek``, pose)
    """

    name = "baseline"
    accepts_action_masks = False  # baselines read the env's masks themselves

    def __init__(self, env) -> None:
        self.env = env

    def reset(self) -> None:
        """Forget any per-episode memory (called by the evaluation at each reset)."""

    def act(self, obs: np.ndarray) -> int:
        raise NotImplementedError

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation)
        if obs.ndim == 3:
            if len(obs) != 1:
                raise ValueError(f"{type(self).__name__} acts in one env; got a batch of {len(obs)} observations")
            return np.array([self.act(obs[0])]), state
        return np.array(self.act(obs)), state


def _greedy_choice(mask: np.ndarray, peek) -> tuple[int, float]:
    """The legal action with the highest ``peek`` (the first, lowest index, of ties) and its peek."""
    legal = np.flatnonzero(mask)
    rewards = np.array([peek(int(a)) for a in legal])
    best = int(np.argmax(rewards))
    return int(legal[best]), float(rewards[best])


class GreedyOracle(Baseline):
    """The oracles (this, ``Lookahead`` and their ``-seen`` forms) keep in ``last_value`` what
    their last choice was worth to them: its peek (greedy) or its best path's total (look-ahead).
    0 means the rule had nothing to take."""

    name = "greedy"
    last_value: float | None = None

    def _oracle(self, obs):
        """``name -> attribute`` of what answers ``peek`` / ``peek_path`` / ``pose``: the env."""
        return lambda name: _attr(self.env, name)

    def act(self, obs):
        action, self.last_value = _greedy_choice(env_masks(self.env), self._oracle(obs)("peek"))
        return action


class RandomLegal(Baseline):
    """A uniformly random legal action at each step (the paper's random baseline).

    :param env: the env it plays
    :param seed: the generator's seed
    """

    name = "random"

    def __init__(self, env, seed: int = 0) -> None:
        super().__init__(env)
        self.rng = np.random.default_rng(seed)

    def act(self, obs):
        return int(self.rng.choice(np.flatnonzero(env_masks(self.env))))


LOOKAHEAD_MAX_DEPTH = 4  # 6^k action sequences per step: 1,296 at k = 4, minutes per episode


class Lookahead(GreedyOracle):
    """The best k-step path by the simulator's ``peek_path`` (an oracle); it takes the path's first move.

    :param env: the env it plays (its ``peek_path``)
    :param k: the depth, 1 to 4
    """

    def __init__(self, env, k: int = 2) -> None:
        super().__init__(env)
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= LOOKAHEAD_MAX_DEPTH:
            raise ValueError(f"lookahead depth k must be an integer in [1, {LOOKAHEAD_MAX_DEPTH}] (it tries 6^k "
                             f"sequences per step), got {k!r}")
        self.k = k
        self.name = f"lookahead-{k}"

    def act(self, obs):
        mask = env_masks(self.env)
        oracle = self._oracle(obs)
        peek_path, start = oracle("peek_path"), oracle("pose")
        best, best_key = None, None
        for seq in itertools.product(range(6), repeat=self.k):
            if not mask[seq[0]]:
                continue
            poses, pose = {start}, start
            ok = True
            for a in seq:
                pose = next_pose(pose, a)
                if pose in poses:  # revisits add nothing a shorter path would not
                    ok = False
                    break
                poses.add(pose)
            if not ok and len(seq) > 1:
                continue
            key = (peek_path(seq), peek_path(seq[:1]), -seq[0])
            if best_key is None or key > best_key:
                best, best_key = seq[0], key
        if best is None:  # every legal path revisits: fall back to greedy
            action, self.last_value = _greedy_choice(mask, oracle("peek"))
            return action
        self.last_value = float(best_key[0])
        return int(best)


class SeenScene:
    """A twin of ``env`` whose layout holds only the objects the observation shows a point of.

    ``sync(obs)`` names those objects (each target or obstacle point goes to the nearest object of
    its class in ``env.layout``), rebuilds the twin when the set grows (``reset(options=...)`` with
    those objects and the episode's first pose, then the env's trajectory stepped again) and
    otherwise steps the twin along the poses it has not followed yet.
    """

    def __init__(self, env) -> None:
        self.env = env
        self.twin = copy.deepcopy(env.unwrapped)
        self.reset()

    def reset(self) -> None:
        self.seen: tuple | None = None

    def seen_objects(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """Indices into the layout's targets and obstacles of which ``obs`` holds a point."""
        layout = _attr(self.env, "layout")
        xyz, cls = ObsLayout.of_space(self.env.observation_space).world_points(obs, _attr(self.env, "grid_shape"))
        out = []
        for cells, cid in ((layout.targets, TARGET), (layout.obstacles, OBSTACLE)):
            pts = xyz[cls == cid, :2]
            if len(cells) == 0 or len(pts) == 0:
                out.append(np.zeros(0, np.int64))
                continue
            d = np.linalg.norm(pts[:, None, :] - (cells[None, :, :] + 0.5), axis=2)
            out.append(np.unique(d.argmin(1)))
        return out[0], out[1]

    def sync(self, obs):
        """The twin, on the env's pose and trajectory, holding what ``obs`` shows."""
        layout = _attr(self.env, "layout")
        traj = list(_attr(self.env, "trajectory"))
        t_idx, o_idx = self.seen_objects(obs)
        seen = (tuple(t_idx.tolist()), tuple(o_idx.tolist()))
        twin = self.twin
        if seen != self.seen or twin.layout is None or twin.trajectory != traj[: len(twin.trajectory)]:
            twin.reset(options={"targets": layout.targets[t_idx], "obstacles": layout.obstacles[o_idx],
                                "pose": tuple(int(v) for v in traj[0])})
            self.seen = seen
        for prev, pose in zip(traj[len(twin.trajectory) - 1 :], traj[len(twin.trajectory) :]):
            action = next(a for a in range(6) if next_pose(prev, a) == pose)
            twin.step(action)
        return twin


class _SeenOracle:
    """Mixin: the oracle's calls go to a ``SeenScene`` twin instead of the env."""

    def __init__(self, env, *args) -> None:
        super().__init__(env, *args)
        self.scene = SeenScene(env)
        self.name = f"{self.name}-seen"

    def reset(self) -> None:
        self.scene.reset()

    def _oracle(self, obs):
        twin = self.scene.sync(obs)
        return lambda name: getattr(twin, name)


class GreedySeen(_SeenOracle, GreedyOracle):
    """Greedy on the objects the observation shows (see ``SeenScene``)."""


class LookaheadSeen(_SeenOracle, Lookahead):
    """Look-ahead on the objects the observation shows (see ``SeenScene``)."""


class _Navigator(Baseline):
    """Shared memory of blocked cells and BFS over poses on the cells believed free."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.reset()

    def reset(self) -> None:
        self.blocked: set[tuple[int, int]] = set()
        self.visited: set[tuple[int, int]] = set()

    def _world(self, obs):
        """World xyz (n, 3) and class ids (n,) of the observation's points."""
        return ObsLayout.of_space(self.env.observation_space).world_points(obs, _attr(self.env, "grid_shape"))

    def _learn(self, obs) -> tuple[int, int]:
        pose = _attr(self.env, "pose")
        self.visited.add(pose[:2])
        mask = env_masks(self.env)
        for a in MOVES:
            if not mask[a]:
                self.blocked.add(next_pose(pose, a)[:2])
        return _attr(self.env, "grid_shape")

    def _bfs(self, start, goal_test, shape):
        """First action of a shortest pose path to a goal pose, or None."""
        nx, ny = shape
        prev = {start: None}
        q = deque([start])
        while q:
            pose = q.popleft()
            if pose != start and goal_test(pose):
                while prev[pose][0] != start:
                    pose = prev[pose][0]
                return prev[pose][1]
            for a in range(6):
                nxt = next_pose(pose, a)
                x, y = nxt[:2]
                if not (0 < x < nx - 1 and 0 < y < ny - 1) or (x, y) in self.blocked or nxt in prev:
                    continue
                prev[nxt] = (pose, a)
                q.append(nxt)
        return None


class Frontier(_Navigator):
    """Nearest pose that would reveal an unobserved floor cell, by BFS, and go there.

    A cell counts as observed when the floor voxel holding its centre is in the cloud. A pose
    would reveal it when the cell lies in the sensor's floor view (near/far edge and field of
    view, from the env's sensor facts) and the straight line to it crosses no cell the agent
    has seen solid (wall, obstacle or target points, or a move its masks refused). A pose the
    agent has stood at is never a goal again: from it the static scene looks the same, so
    the walk cannot stall while an untried revealing pose is reachable.
    """

    name = "frontier"

    def __init__(self, env) -> None:
        cfg = env.unwrapped.config
        self.voxel = cfg.map.background_voxel
        self.view = floor_view(cfg.sensor)
        self.half_fov = math.radians(cfg.sensor.fov[0]) / 2
        super().__init__(env)

    def reset(self) -> None:
        super().reset()
        self.tried: set[tuple[int, int, int]] = set()

    def _occupancy(self, xyz, cls, shape) -> np.ndarray:
        """(nx, ny) bool: cells seen solid. A point on a face is given to both cells it touches,
        then the cells whose floor was seen are cleared (a solid cell shows no floor)."""
        nx, ny = shape
        occ = np.zeros(shape, dtype=bool)
        solid = xyz[np.isin(cls, (WALL, OBSTACLE, TARGET)), :2]
        for dx in (-0.05, 0.05):
            for dy in (-0.05, 0.05):
                ij = np.floor(solid + (dx, dy)).astype(int)
                ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
                occ[ij[ok, 0], ij[ok, 1]] = True
        floor = np.floor(xyz[cls == FLOOR, :2]).astype(int)
        occ[np.clip(floor[:, 0], 0, nx - 1), np.clip(floor[:, 1], 0, ny - 1)] = False
        for x, y in self.blocked:
            occ[x, y] = True
        return occ

    def act(self, obs):
        shape = self._learn(obs)
        here = _attr(self.env, "pose")
        self.tried.add(here)
        nx, ny = shape
        xyz, cls = self._world(obs)
        vox = {tuple(v) for v in np.floor(xyz[cls == FLOOR, :2] / self.voxel).astype(int).tolist()}
        unseen = [(x, y) for x in range(1, nx - 1) for y in range(1, ny - 1)
                  if (x, y) not in self.blocked
                  and (int((x + 0.5) // self.voxel), int((y + 0.5) // self.voxel)) not in vox]
        if not unseen:
            return int(ROTATE_CCW)
        cells = np.array(unseen, dtype=np.float64)
        occ = self._occupancy(xyz, cls, shape)
        near, far = self.view
        tan = math.tan(self.half_fov)
        frac = np.linspace(0.0, 1.0, int(math.ceil(3 * far)) + 2)[1:-1]  # samples strictly between

        def sees_unseen(pose):
            if pose in self.tried:
                return False
            x, y, h = pose
            fx, fy = HEADING_STEPS[h]
            d = cells - (x, y)
            depth = d[:, 0] * fx + d[:, 1] * fy
            lateral = np.abs(-d[:, 0] * fy + d[:, 1] * fx)
            d = d[(depth >= near) & (depth <= far) & (lateral <= depth * tan)]
            if not len(d):
                return False
            line = (x + 0.5) + d[:, None, 0] * frac, (y + 0.5) + d[:, None, 1] * frac  # (cells, samples)
            ix, iy = np.floor(line[0]).astype(int), np.floor(line[1]).astype(int)
            end = (ix == x + d[:, None, 0].astype(int)) & (iy == y + d[:, None, 1].astype(int))
            start = (ix == x) & (iy == y)
            hit = occ[np.clip(ix, 0, nx - 1), np.clip(iy, 0, ny - 1)] & ~end & ~start
            return bool((~hit.any(axis=1)).any())

        a = self._bfs(here, sees_unseen, shape)
        return int(a) if a is not None else int(ROTATE_CCW)


def floor_view(sensor) -> tuple[float, float]:
    """(near, far) horizontal distances at which a sensor (an ``search_coverage_envs.config.SensorConfig``) sees
    the floor: the lower edge of its vertical field of view meets the floor at ``near``; the
    depth range ends at ``far`` (max_range, along the ray). The default sensor's: the env card, "Heights".
    """
    down = math.radians(sensor.fov[1] / 2 + sensor.pitch)  # the steepest ray, below the horizon
    near = sensor.height / math.tan(down) if down > 0 else math.inf
    far = sensor.max_range
    return (min(near, far), far)


class Lawnmower(_Navigator):
    """Sweeps the room in parallel lanes, line by line, as a lawnmower does.

    :param env: the env it plays
    :param spacing: cells between the sweep's lanes
    """

    name = "lawnmower"

    def __init__(self, env, spacing: int = 3) -> None:
        self.spacing = spacing
        super().__init__(env)

    def reset(self) -> None:
        super().reset()
        self.waypoints: deque | None = None

    def _plan(self, shape, start):
        nx, ny = shape
        rows = list(range(1, ny - 1, self.spacing))
        pts = []
        for i, y in enumerate(rows):
            xs = (1, nx - 2) if i % 2 == 0 else (nx - 2, 1)
            h = 0 if xs[1] > xs[0] else 2
            pts += [(xs[0], y, h), (xs[1], y, h), (xs[1], y, 1)]
        return deque(pts)

    def act(self, obs):
        shape = self._learn(obs)
        start = _attr(self.env, "pose")
        if self.waypoints is None:
            self.waypoints = self._plan(shape, start)
        for _ in range(len(self.waypoints) + 1):
            if not self.waypoints:
                self.waypoints = self._plan(shape, start)
            goal = self.waypoints[0]
            if start == goal or goal[:2] in self.blocked:
                self.waypoints.popleft()
                continue
            a = self._bfs(start, lambda p, g=goal: p == g, shape)
            if a is None:
                self.waypoints.popleft()
                continue
            return int(a)
        return int(ROTATE_CCW)


# The one table of baseline names: name -> factory(env, seed). A family with a parameter is a
# pattern whose groups the factory takes after (env, seed). A new baseline is one entry here
# (or register_baseline from outside) plus its tests; the CLI's help and errors read this table.
BASELINES: dict[str, Callable[..., Baseline]] = {
    "greedy": lambda env, seed: GreedyOracle(env),
    "greedy-seen": lambda env, seed: GreedySeen(env),
    "random": lambda env, seed: RandomLegal(env, seed),
    "frontier": lambda env, seed: Frontier(env),
    "lawnmower": lambda env, seed: Lawnmower(env),
}
BASELINE_FAMILIES: dict[str, tuple[str, Callable[..., Baseline]]] = {
    # display name -> (pattern, factory(env, seed, *groups))
    "lookahead-K": (r"lookahead-(-?\d+)", lambda env, seed, k: Lookahead(env, int(k))),
    "lookahead-K-seen": (r"lookahead-(-?\d+)-seen", lambda env, seed, k: LookaheadSeen(env, int(k))),
}


def register_baseline(name: str, factory: Callable[..., Baseline]) -> None:
    """Add a baseline under ``name``: ``factory(env, seed)`` builds it for one env."""
    if not isinstance(name, str) or not name or name.endswith(".zip"):
        raise ValueError(f"a baseline name must be a non-empty string that is not a .zip path, got {name!r}")
    if name in BASELINES:
        raise ValueError(f"baseline {name!r} is already registered")
    BASELINES[name] = factory


def baseline_names() -> str:
    """Every baseline name, families as their pattern (for help texts and errors)."""
    return ", ".join([*BASELINES, *BASELINE_FAMILIES])


def make_baseline(name: str, env, seed: int = 0) -> Baseline:
    """The baseline ``name`` (a name of :data:`BASELINES` or a member of a family, e.g. ``lookahead-2``) for ``env``."""
    if name in BASELINES:
        return BASELINES[name](env, seed)
    for pattern, factory in BASELINE_FAMILIES.values():
        match = re.fullmatch(pattern, name)
        if match:
            return factory(env, seed, *match.groups())
    if name.startswith("lookahead-"):
        raise ValueError(f"baseline {name!r}: lookahead needs an integer depth, e.g. lookahead-2 or lookahead-2-seen")
    raise ValueError(f"unknown baseline {name!r}; choose from {baseline_names()}")
