"""The update's time under glibc's malloc and under jemalloc, alternating in one run.

A default run makes millions of minor page faults (issue 46): this asks whether another
allocator, preloaded, makes the update faster. Each configuration runs in its own process
(``LD_PRELOAD`` must be set before Python starts): it builds the shipped default (as
``train_throughput.py`` does), fills ``--warmup`` steps, then times ``--updates`` calls of
``train(1, 32)`` on the thread's CPU clock (one torch thread), and counts the minor page faults
per update. The configurations alternate ``--rounds`` times; the report gives each one's
median ms per update and its ratio to glibc's.

- ``glibc``: the default allocator;
- ``jemalloc``: ``libjemalloc.so.2`` preloaded with its default page decay;
- ``jemalloc-retain``: the same, keeping freed pages (``dirty_decay_ms:-1,muzzy_decay_ms:-1``).

    python benchmarks/allocator.py [--rounds 2] [--updates 60] [--json PATH]

jemalloc is a system library (Debian: ``apt-get install libjemalloc2``); without it only glibc runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from _report import emit

JEMALLOC = "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"
CONFIGS = {
    "glibc": {},
    "jemalloc": {"LD_PRELOAD": JEMALLOC},
    "jemalloc-retain": {"LD_PRELOAD": JEMALLOC, "MALLOC_CONF": "dirty_decay_ms:-1,muzzy_decay_ms:-1"},
}


def child(warmup: int, updates: int) -> None:
    import resource
    import time

    import torch as th
    from train_throughput import build

    th.set_num_threads(1)
    model = build(0, warmup)
    model.learn(warmup + 1)
    for _ in range(5):
        model.train(1, 32)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    start = time.thread_time()
    for _ in range(updates):
        model.train(1, 32)
    ms = 1e3 * (time.thread_time() - start) / updates
    faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / updates
    print(json.dumps({"ms_per_update": ms, "minor_faults_per_update": faults}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--updates", type=int, default=60)
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--json", default=None)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        return child(args.warmup, args.updates)
    configs = {k: v for k, v in CONFIGS.items() if "LD_PRELOAD" not in v or os.path.exists(v["LD_PRELOAD"])}
    if len(configs) < len(CONFIGS):
        print(f"{JEMALLOC} not found: glibc only", file=sys.stderr)
    runs: dict[str, list[dict]] = {k: [] for k in configs}
    for _ in range(args.rounds):
        for name, extra in configs.items():
            env = {**os.environ, "OMP_NUM_THREADS": "1", **extra}
            out = subprocess.run(
                [sys.executable, __file__, "--child", "--warmup", str(args.warmup), "--updates", str(args.updates)],
                env=env,
                check=True,
                capture_output=True,
                text=True,
            )
            runs[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
    base = statistics.median(r["ms_per_update"] for r in runs["glibc"])
    result = {}
    for name, rs in runs.items():
        ms = statistics.median(r["ms_per_update"] for r in rs)
        result[name] = {
            "ms_per_update": [round(r["ms_per_update"], 1) for r in rs],
            "median_ms": round(ms, 1),
            "speed_vs_glibc": round(base / ms, 3),
            "minor_faults_per_update": round(statistics.median(r["minor_faults_per_update"] for r in rs)),
        }
    emit(result, args.json)


if __name__ == "__main__":
    main()
