"""Planning at deploy time over a map built from what the agent has seen.

- :class:`SeenMap`: a model of the scene made from the observations alone: the scene's room (the
  same in every layout of a scene, so fair prior knowledge), the cells that the observed target
  and obstacle points fall in, and the poses read from the agent row of each observation. It
  never reads the env's layout, objects, trajectory or ``peek``: it keeps a twin env of the same
  configuration, reset to hold only the seen objects and stepped along the seen poses, and its
  ``peek`` / ``peek_path`` predict what a move would reveal if the world held only what has been seen.
- :class:`SeenPlanner`: wraps a loaded model with SB3's ``predict(obs, state, episode_start,
  deterministic, action_masks)``. It scores each legal action by the seen map's predicted gains
  along its best two-step path, and by the model's own Q, and combines them by one of the rules
  of :data:`PLANNERS`.

``evaluate --plan`` (and ``enjoy``, ``record-episode``) play a model through it; plain play stays
the network alone.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import numpy as np

from search_coverage_envs.contract import HEADING_STEPS, OBSTACLE, TARGET, ObsLayout, next_pose, to_world

from .masks import validate_masks


def observed_pose(obs: np.ndarray, layout: ObsLayout, grid_shape: tuple[int, int]) -> tuple[int, int, int]:
    """The agent's pose (cell x, cell y, heading) from its observation's agent row."""
    x, y, _ = to_world(np.asarray(obs)[0, layout.xyz], grid_shape)
    cos, sin = np.asarray(obs)[0, layout.heading]
    heading = int(np.argmax([cos * dx + sin * dy for dx, dy in HEADING_STEPS]))
    return int(np.floor(x)), int(np.floor(y)), heading


def observed_cells(obs: np.ndarray, layout: ObsLayout, grid_shape: tuple[int, int],
                   *classes: int) -> tuple[np.ndarray, ...]:
    """For each of ``classes``, the distinct cells (n, 2) that the observation's points of it fall in."""
    xyz, ids = layout.world_points(obs, grid_shape)  # once for every class
    out = []
    for cls in classes:
        pts = xyz[ids == cls, :2]
        out.append(np.unique(np.floor(pts).astype(np.int64), axis=0) if len(pts) else np.zeros((0, 2), np.int64))
    return tuple(out)


class SeenMap:
    """The scene as the observations show it (see the module's docstring).

    :param env: the env the agent plays, used for its configuration only (the room, the sensor,
        the reward); its layout, objects and ``peek`` are never read
    """

    def __init__(self, env) -> None:
        base = env.unwrapped
        self.grid_shape = tuple(base.grid_shape)
        self.layout = ObsLayout.of_space(base.observation_space)
        self.twin = copy.deepcopy(base)  # the same configuration; reset below with seen objects only
        try:  # no limit of its own: it follows any episode
            self.twin.config = dataclasses.replace(base.config, max_episode_steps=None)
        except ValueError:  # a time feature whose horizon is the limit: keep the config
            pass
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next observation starts a new one."""
        self.poses: list[tuple[int, int, int]] = []
        self.targets = np.zeros((0, 2), dtype=np.int64)
        self.obstacles = np.zeros((0, 2), dtype=np.int64)
        self._built: tuple | None = None
        self._followed = 0

    def update(self, obs: np.ndarray):
        """Take in one observation of the episode (in order) and return the twin, on its pose."""
        pose = observed_pose(obs, self.layout, self.grid_shape)
        if self.poses and pose != self.poses[-1] and pose not in [next_pose(self.poses[-1], a) for a in range(6)]:
            self.reset()  # a jump: a new episode (or a skipped step)
        if not self.poses or pose != self.poses[-1]:
            self.poses.append(pose)
        # Objects once seen stay seen: the observation keeps at most max_points of the map.
        targets, obstacles = observed_cells(obs, self.layout, self.grid_shape, TARGET, OBSTACLE)
        self.targets, self.obstacles = _union(self.targets, targets), _union(self.obstacles, obstacles)
        key = (self.poses[0], self.targets.tobytes(), self.obstacles.tobytes())
        if key != self._built:
            self.twin.reset(options={"targets": self.targets, "obstacles": self.obstacles, "pose": self.poses[0]})
            self._built, self._followed = key, 1
        for prev, pose in zip(self.poses[self._followed - 1 :], self.poses[self._followed :]):
            self.twin.step(next(a for a in range(6) if next_pose(prev, a) == pose))
        self._followed = len(self.poses)
        return self.twin

    def peek(self, action: int) -> float:
        """The gain the twin predicts for ``action`` now."""
        return float(self.twin.peek(action))

    def peek_path(self, actions) -> float:
        return float(self.twin.peek_path(actions))

    @property
    def pose(self) -> tuple[int, int, int]:
        return self.poses[-1]


def _union(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if len(b) == 0:
        return a
    return np.unique(np.concatenate([a, b]), axis=0) if len(a) else b


def two_step_gains(seen: SeenMap, mask: np.ndarray) -> np.ndarray:
    """(A,): for each legal first action, the seen map's best total over two moves (paths that
    revisit a pose are skipped, as in ``Lookahead``); -inf where illegal."""
    out = np.full(len(mask), -np.inf)
    start = seen.pose
    for a in np.flatnonzero(mask):
        first = next_pose(start, int(a))
        out[a] = seen.peek_path([int(a)])  # a second move that revisits a pose adds nothing
        for b in range(len(mask)):
            if next_pose(first, b) not in (start, first):
                out[a] = max(out[a], seen.peek_path([int(a), b]))
    return out


@dataclass(frozen=True)
class Rule:
    """How a planner combines the seen map's two-step gains ``g`` (A,) and the model's Q (A,).

    :param kind: ``"threshold"``: the most-gaining path's first move while its gain is at least
        ``value`` points (ties to the higher Q), the Q-argmax after; ``"mix"``: argmax of
        ``g + value * Q``
    :param value: the threshold in points, or the weight of Q
    """

    kind: str
    value: float

    def choose(self, gains: np.ndarray, q: np.ndarray, mask: np.ndarray) -> int:
        q = np.where(mask, q, -np.inf)
        if self.kind == "threshold":
            best = gains.max()
            if best >= self.value and best > 0:
                tied = np.flatnonzero(gains >= best - 1e-9)
                return int(tied[np.argmax(q[tied])])
            return int(np.argmax(q))
        return int(np.argmax(np.where(mask, gains + self.value * q, -np.inf)))


# The planners by name; `--plan` alone selects the first: the seen map's best two-step path while
# anything is in view, the learned Q once nothing is. Chosen on layouts 1000-1029 with the shipped
# agent: threshold 0, 4, 10, 20 and mix 0.1, 0.3, 1 (docs/results.md, "Planning over the seen map").
PLANNERS: dict[str, Rule] = {
    "seen2": Rule("threshold", 0.0),
    "seen2-mix": Rule("mix", 0.1),
}
DEFAULT_PLANNER = next(iter(PLANNERS))


class SeenPlanner:
    """A loaded model that plans over the seen map (SB3's ``predict``).

    :param model: one of our algorithms (Q-values from ``masked_argmax``'s reader)
    :param env: the env it plays, for its configuration (see :class:`SeenMap`)
    :param rule: a name of :data:`PLANNERS` or a :class:`Rule`
    """

    accepts_action_masks = True

    def __init__(self, model, env, rule: str | Rule = DEFAULT_PLANNER) -> None:
        if isinstance(rule, str):
            rule = parse_rule(rule)
        if not hasattr(model, "_q_numpy"):
            raise ValueError(f"a planner needs a model of ours with Q-values, got {type(model).__name__}")
        self.model, self.rule = model, rule
        self.name = next((k for k, v in PLANNERS.items() if v == rule), f"{rule.kind}-{rule.value:g}")
        self.seen = SeenMap(env)
        self.forwards = 0  # network forwards made, for the cost per decision
        self.last_q: np.ndarray | None = None

    def reset(self) -> None:
        self.seen.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True, action_masks=None):
        obs = np.asarray(observation)
        single = obs.ndim == 2
        batch = obs[None] if single else obs
        if batch.shape[0] != 1:
            raise ValueError(f"the planner plays one env at a time, got a batch of {batch.shape[0]} observations")
        if episode_start is not None and np.asarray(episode_start).any():
            self.seen.reset()
        n = int(self.model.action_space.n)
        mask = validate_masks(np.ones(n, bool) if action_masks is None else action_masks, n, 1)[0]
        self.seen.update(batch[0])
        gains = two_step_gains(self.seen, mask)
        self.model.policy.set_training_mode(False)
        q = self.model._q_numpy(batch)[0]
        self.forwards += 1
        self.last_q = q  # (A,) this decision's Q, for a caller that also wants it
        action = self.rule.choose(gains, q, mask)
        return (np.int64(action) if single else np.array([action])), state


def parse_rule(text: str) -> Rule:
    """A name of :data:`PLANNERS`, or a rule spelled ``threshold:POINTS`` or ``mix:WEIGHT``."""
    if text in PLANNERS:
        return PLANNERS[text]
    kind, _, value = text.partition(":")
    try:
        number = float(value)
    except ValueError:
        number = None
    if kind not in ("threshold", "mix") or number is None or not np.isfinite(number) or number < 0:
        raise ValueError(f"unknown planner {text!r}; choose from {', '.join(PLANNERS)}, or threshold:POINTS / "
                         "mix:WEIGHT with a number >= 0")
    return Rule(kind, number)


def make_planner(name: str | None, model, env) -> SeenPlanner:
    """``--plan [NAME]``: the planner ``name`` (None: the shipped one) around ``model``."""
    return SeenPlanner(model, env, parse_rule(DEFAULT_PLANNER if name in (None, "") else name))


__all__ = ["DEFAULT_PLANNER", "PLANNERS", "Rule", "SeenMap", "SeenPlanner", "make_planner", "observed_cells", "parse_rule",
           "observed_pose", "two_step_gains"]

