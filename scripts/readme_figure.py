"""The README's picture: agents on one layout, their paths on the top-down cloud and their points
over steps, played as the protocol plays them (masked, deterministic).

    python scripts/readme_figure.py --agents pretrained/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip greedy \\
        --seed 1000 --out docs/agent_vs_greedy.png
"""

from __future__ import annotations

import argparse
import os
import sys

from sb3_pointcloud.evaluation import agent_labels, load_agent, record_episode
from sb3_pointcloud.experiment import make_env
from sb3_pointcloud.model_files import model_env_options
from sb3_pointcloud.plots import plot_head_to_head


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", nargs="+", required=True, help="model .zip files or baseline names")
    p.add_argument("--labels", nargs="*", default=None, help="one label per agent (default: from the paths)")
    p.add_argument("--env", default="SearchCoverage-v0")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=1000, help="the layout: reset(seed=SEED)")
    p.add_argument("--out", default="docs/agent_vs_greedy.png")
    a = p.parse_args()
    labels = a.labels or agent_labels(a.agents)
    if len(labels) != len(a.agents):
        raise SystemExit(f"--labels: {len(labels)} labels for {len(a.agents)} agents")
    episodes = {}
    for spec, label in zip(a.agents, labels):
        options = model_env_options(spec, a.steps) if spec.endswith(".zip") else {}
        env = make_env(a.env, options, a.steps)
        frames, _ = record_episode(load_agent(spec, env, seed=a.seed), env, a.steps, a.seed)
        episodes[label] = frames
        print(f"{label}: {frames[-1]['points']} points at step {len(frames) - 1}")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    plot_head_to_head(episodes, a.out, title=f"{a.env}, layout reset(seed={a.seed}), {a.steps} steps")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
