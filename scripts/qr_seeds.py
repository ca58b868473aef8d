"""MaskedQRDQN's tiny learning test (tests/sb3_pointcloud/test_learning.py) over several seeds.

Prints, per seed, the mean return on the test's 10 held-out layouts (random legal: 107.8).
Run against another checkout with PYTHONPATH (from that checkout's folder, so it imports that
checkout's test config):

    python scripts/qr_seeds.py --steps 3000 --seeds 0 1 2 3 [--threads 1]
    cd /tmp/old && PYTHONPATH=/tmp/old python /work/main/scripts/qr_seeds.py --steps 3000 --seeds 0 1 2 3
"""

from __future__ import annotations

import argparse
import os
import sys

import torch as th


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--threads", type=int, default=None)
    a = p.parse_args()
    if a.threads:
        th.set_num_threads(a.threads)
    sys.path.insert(0, os.path.join(os.getcwd(), "tests", "sb3_pointcloud"))
    import test_learning as tl
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, MaskedQRDQN
    from search_coverage_envs.search_coverage import SearchCoverageEnv

    head = tl.CONFIGS[MaskedQRDQN][0]
    for seed in a.seeds:
        env = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**tl.KW)), n_envs=1, seed=seed)
        model = MaskedQRDQN("PointCloudPolicy", env, policy_kwargs={"features_extractor_kwargs": tl.EX, "net_arch": [64],
                                                                    **head},
                            learning_starts=300, buffer_size=20_000, batch_size=32, train_freq=2, gradient_steps=1,
                            target_update_interval=300, exploration_fraction=0.5, exploration_final_eps=0.05, seed=seed,
                            gamma=0.95, learning_rate=1e-3)
        model.learn(a.steps)
        ret = tl._mean_return(lambda o, m, model=model: int(model.predict(o, deterministic=True, action_masks=m)[0]))
        print(f"seed {seed}: {ret:.1f}", flush=True)


if __name__ == "__main__":
    main()
