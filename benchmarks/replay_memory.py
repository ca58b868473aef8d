"""Replay memory per transition: PointCloudReplayBuffer (compact) against SB3's ReplayBuffer.

Both are allocated for the default env's observation (513 x 11 float32) and their array bytes
counted; the figure for 1M transitions (the paper's Rainbow buffer) is projected from that.

    python benchmarks/replay_memory.py
"""

from __future__ import annotations

import json

from stable_baselines3.common.buffers import ReplayBuffer

from sb3_pointcloud.buffers import PointCloudReplayBuffer
from search_coverage_envs.search_coverage import SearchCoverageEnv

N = 2000


def main() -> None:
    env = SearchCoverageEnv(sensor_resolution=(8, 6))
    ours = PointCloudReplayBuffer(N, env.observation_space, env.action_space, device="cpu")
    sb3 = ReplayBuffer(N, env.observation_space, env.action_space, device="cpu")
    sb3_bytes = sum(getattr(sb3, k).nbytes for k in ("observations", "next_observations", "actions", "rewards",
                                                     "dones", "timeouts")) / N
    ours_bytes = ours.nbytes_per_transition()
    res = {
        "observation_shape": list(env.observation_space.shape),
        "sb3_bytes_per_transition": round(sb3_bytes),
        "ours_bytes_per_transition": round(ours_bytes),
        "ratio": round(sb3_bytes / ours_bytes, 2),
        "sb3_GB_per_1M": round(sb3_bytes * 1e6 / 1e9, 2),
        "ours_GB_per_1M": round(ours_bytes * 1e6 / 1e9, 2),
    }
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
