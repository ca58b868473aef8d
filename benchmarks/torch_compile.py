"""Does ``torch.compile`` speed up the CPU preset's learner update? Eager and compiled
extractors (inductor, ``dynamic=False``) timed alternately in one process, the same batches and
the same update as ``learner_update.py`` (C51, double DQN, Adam).

    python benchmarks/torch_compile.py [--rounds 3] [--updates 30]
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time

import torch as th

sys.path.insert(0, os.path.dirname(__file__))
import learner_update as lu  # noqa: E402

from sb3_pointcloud.extractor import CPU_PRESET  # noqa: E402
from search_coverage_envs.search_coverage import SearchCoverageEnv  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--updates", type=int, default=30)
    a = p.parse_args()
    th.manual_seed(0)
    pool = lu.observations(4 * lu.B)
    space = SearchCoverageEnv(sensor_resolution=(8, 6)).observation_space
    support = th.linspace(lu.V_MIN, lu.V_MAX, lu.N_ATOMS)
    g = th.Generator().manual_seed(0)
    batches = []
    for _ in range(3):
        i, j = th.randint(len(pool), (lu.B,), generator=g), th.randint(len(pool), (lu.B,), generator=g)
        batches.append((pool[i], pool[j], th.randint(6, (lu.B,), generator=g), th.rand(lu.B, generator=g) * 10,
                        (th.rand(lu.B, generator=g) < 0.05).float()))
    kw = dict(CPU_PRESET)
    arch = kw.pop("arch")
    online = lu.Ours(space, arch, **kw)
    target = copy.deepcopy(online).eval()
    eager = lu.make_update(online, target, support, True)
    on2, ta2 = copy.deepcopy(online), copy.deepcopy(target)
    on2.ex, ta2.ex = th.compile(on2.ex, dynamic=False), th.compile(ta2.ex, dynamic=False)
    compiled = lu.make_update(on2, ta2, support, False)
    t0 = time.time()
    compiled(*batches[0])
    compiled(*batches[1])
    print(f"compile: {time.time() - t0:.0f} s", flush=True)
    for r in range(a.rounds):
        for name, update in (("eager", eager), ("compiled", compiled)):
            print(f"round {r} {name:9s} {lu.time_updates(update, batches, a.updates):6.2f} updates/s", flush=True)


if __name__ == "__main__":
    main()
