"""Tried, not adopted (docs/results.md): the seen2 planner plus the gain head's expected discovery.

Each legal move scores its seen-map two-step gain plus WEIGHT x the gain head's excess over the
seen map's one-step gain (what the network expects to find beyond what has been seen), ties to
the higher Q, the Q-argmax when nothing scores. On layouts 1000..1000+EPISODES with the shipped
agent; WEIGHT 0 is `seen2`. Run from the repository root:

    python scripts/planner_discover.py WEIGHT [EPISODES]
"""

import json
import sys
import time

import gymnasium as gym
import numpy as np
import torch as th

import search_coverage_envs  # noqa: F401
from sb3_pointcloud import CollisionFreeWrapper
from sb3_pointcloud.evaluation import load_model, run_agent
from sb3_pointcloud.masks import validate_masks
from sb3_pointcloud.planner import Rule, SeenPlanner, two_step_gains


class Discover(SeenPlanner):
    def __init__(self, model, env, weight: float) -> None:
        super().__init__(model, env, Rule("threshold", 0.0))
        self.weight = weight

    def predict(self, observation, state=None, episode_start=None, deterministic=True, action_masks=None):
        batch = np.asarray(observation, dtype=np.float32)[None]
        n = int(self.model.action_space.n)
        mask = validate_masks(action_masks, n, 1)[0]
        self.seen.update(batch[0])
        g2 = two_step_gains(self.seen, mask)
        p1 = np.array([self.seen.peek_path([a]) if mask[a] else 0.0 for a in range(n)])
        self.model.policy.set_training_mode(False)
        obs_t, _ = self.model.policy.obs_to_tensor(batch)
        with th.inference_mode():
            logits, head = self.model.q_net.logits_and_gains(obs_t)
            q = np.where(mask, self.model.q_net.expected(logits)[0].numpy(), -np.inf)
        head = np.expm1(head[0].float().numpy())
        score = np.where(mask, g2 + self.weight * np.clip(head - p1, 0, None), -np.inf)
        if score.max() > 0:
            tied = np.flatnonzero(score >= score.max() - 1e-9)
            return np.int64(tied[np.argmax(q[tied])]), state
        return np.int64(np.argmax(q)), state


def main() -> None:
    th.set_num_threads(1)
    weight, episodes = float(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 30
    env = CollisionFreeWrapper(gym.make("SearchCoverage-v0", max_episode_steps=100, trail=True, time_feature=True,
                                        time_horizon=100))
    model = load_model("pretrained/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip")
    t0 = time.process_time()
    pts = run_agent(Discover(model, env, weight), env, episodes, 100, seed=1000)["points"]
    mean = pts.mean(0)
    print(json.dumps({"weight": weight, **{f"step{t}": float(mean[t]) for t in (5, 10, 20, 50, 100)},
                      "area": float(pts[:, 1:].mean()), "cpu_s": time.process_time() - t0}))


if __name__ == "__main__":
    main()
