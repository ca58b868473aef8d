"""MaskedQRDQN's tiny learning test (tests/sb3_pointcloud/test_learning.py) over several seeds.

Prints, per seed, the mean return on the test's 10 held-out layouts (random legal: 107.8).
Run against another checkout with PYTHONPATH (from that checkout's folder, so it imports that
checkout's presets):

    python scripts/qr_seeds.py --steps 3000 --seeds 0 1 2 3 [--threads 1]
    cd /tmp/old && PYTHONPATH=/tmp/old python /work/main/scripts/qr_seeds.py --steps 3000 --seeds 0 1 2 3
"""

from __future__ import annotations

import argparse

import torch as th


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--threads", type=int, default=None)
    a = p.parse_args()
    if a.threads:
        th.set_num_threads(a.threads)
    from sb3_pointcloud import MaskedQRDQN
    from sb3_pointcloud.presets import (
        TINY_LEARNING_ALGO,
        TINY_LEARNING_ENV,
        TINY_LEARNING_EXTRACTOR,
        TINY_LEARNING_HEADS,
        tiny_learning_return,
        tiny_vec_env,
    )

    ex = {**TINY_LEARNING_EXTRACTOR, "egocentric": True}
    for seed in a.seeds:
        env = tiny_vec_env(seed=seed, **TINY_LEARNING_ENV)
        model = MaskedQRDQN("PointCloudPolicy", env, policy_kwargs={"features_extractor_kwargs": ex, "net_arch": [64],
                                                                    **TINY_LEARNING_HEADS["masked_qrdqn"]},
                            seed=seed, learning_rate=1e-3, **TINY_LEARNING_ALGO)
        model.learn(a.steps)
        ret = tiny_learning_return(lambda o, m, model=model: int(model.predict(o, deterministic=True, action_masks=m)[0]))[0]
        print(f"seed {seed}: {ret:.1f}", flush=True)


if __name__ == "__main__":
    main()
