"""Prototype planners, measured and not adopted (docs/results.md, "Tried, not adopted").

- ``explore:W``: seen2 plus the expected points of the targets not yet seen. U is the scene's
  object cells (fair prior: the same in every layout) whose floor no scan of the seen map has
  shown and that hold no seen object or visited pose; a path that shows the floor of cells R for
  the first time adds ``W * k_unseen * |R & U| / |U|``, with ``k_unseen`` the scene's target count
  less the seen target cells. The threshold rule then takes the best path while any scores.
- ``depth:D``: seen2's threshold rule over the best D-move path on the seen map (D = 2 is seen2).

    python scripts/planner_variants.py explore:50 --agent pretrained/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip \
        --seed 1000 --episodes 30 --out runs/planner_variants/explore50

It runs ``evaluate --plan`` with the variant in place of the shipped planner.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from sb3_pointcloud import planner as P
from sb3_pointcloud.masks import validate_masks
from search_coverage_envs.contract import FLOOR, next_pose


def deep_gains(seen: P.SeenMap, mask: np.ndarray, depth: int) -> np.ndarray:
    """(A,): each legal first move's best total over paths of up to ``depth`` moves that revisit no pose."""
    out = np.full(len(mask), -np.inf)

    def best(path: list[int], poses: list) -> float:
        total = seen.peek_path(path)
        if len(path) < depth:
            for b in range(len(mask)):
                nxt = next_pose(poses[-1], b)
                if nxt not in poses:
                    total = max(total, best(path + [b], poses + [nxt]))
        return total

    for a in np.flatnonzero(mask):
        out[a] = best([int(a)], [seen.pose, next_pose(seen.pose, int(a))])
    return out


class VariantPlanner(P.SeenPlanner):
    def __init__(self, model, env, kind: str, value: float) -> None:
        super().__init__(model, env, P.Rule("threshold", 0.0))
        self.kind, self.value = kind, value
        base = env.unwrapped
        self.n_targets = base.config.scene.n_targets
        self.object_cells = {tuple(c) for c in base.static.object_cells.tolist()}

    def _new_floor_cells(self, twin, pose) -> set:
        keys, reps = twin._scan(pose)  # the twin is the planner's own env; a prototype reads its scans
        fresh = ~twin.map.seen[keys] & (twin.map.key_class(keys) == FLOOR)
        return {tuple(c) for c in np.floor(reps[fresh, :2]).astype(np.int64).tolist()}

    def _discovery(self, twin, mask: np.ndarray) -> np.ndarray:
        k_unseen = max(0, self.n_targets - len(self.seen.targets))
        extra = np.zeros(len(mask))
        if k_unseen == 0 or self.value <= 0:
            return extra
        m = twin.map
        keys = m.order[m.key_class(m.order) == FLOOR]
        shown = {tuple(c) for c in np.floor(m.rep[keys, :2]).astype(np.int64).tolist()}
        taken = {tuple(c) for c in np.concatenate([self.seen.targets, self.seen.obstacles]).tolist()}
        unseen = self.object_cells - shown - taken - {p[:2] for p in self.seen.poses}
        if not unseen:
            return extra
        nx, ny = twin._blocked.shape
        start = self.seen.pose
        for a in np.flatnonzero(mask):
            first = next_pose(start, int(a))
            c1 = self._new_floor_cells(twin, first) & unseen
            most = len(c1)
            for b in range(len(mask)):
                second = next_pose(first, b)
                u, v = second[:2]
                if second in (start, first) or not (0 <= u < nx and 0 <= v < ny) or twin._blocked[u, v]:
                    continue
                most = max(most, len(c1 | (self._new_floor_cells(twin, second) & unseen)))
            extra[a] = self.value * k_unseen * most / len(unseen)
        return extra

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True, action_masks=None):
        obs = np.asarray(observation)
        batch = obs[None] if obs.ndim == 2 else obs
        if episode_start is not None and np.asarray(episode_start).any():
            self.seen.reset()
        n = int(self.model.action_space.n)
        mask = validate_masks(np.ones(n, bool) if action_masks is None else action_masks, n, 1)[0]
        twin = self.seen.update(batch[0])
        if self.kind == "depth":
            gains = deep_gains(self.seen, mask, int(self.value))
        else:
            gains = P.two_step_gains(self.seen, mask) + self._discovery(twin, mask)
        self.model.policy.set_training_mode(False)
        q = self.model._q_numpy(batch)[0]
        self.forwards += 1
        action = self.rule.choose(gains, q, mask)
        return (np.int64(action) if obs.ndim == 2 else np.array([action])), state


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("variant", help="explore:WEIGHT or depth:MOVES")
    p.add_argument("--agent", required=True)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    kind, _, value = args.variant.partition(":")
    if kind not in ("explore", "depth") or not value:
        p.error(f"variant: expected explore:WEIGHT or depth:MOVES, got {args.variant!r}")
    P.make_planner = lambda name, model, env: VariantPlanner(model, env, kind, float(value))
    from sb3_pointcloud.cli import main as cli

    return cli(
        [
            "evaluate",
            "--agents",
            args.agent,
            "--plan",
            "--seed",
            str(args.seed),
            "--episodes",
            str(args.episodes),
            "--steps",
            "100",
            "--out",
            args.out,
            "--no-progress",
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
