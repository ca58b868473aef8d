"""One update's CPU for the default and for presets of ``rainbow.yml``, in one run.

Each preset's section (``<preset>-SearchCoverage-v0``) gives what an update depends on: the
network (``policy_kwargs``), ``batch_size`` and ``double_q``. Every model is built as
``train_throughput.py`` builds the default, filled with ``--warmup`` steps, then the models take
turns: ``--rounds`` rounds of ``--updates`` calls of ``train(1, batch)`` each, on the thread's CPU
clock (one torch thread). Reported per model: the median ms an update, its ratio to the default's
in the same run, the ms per sampled transition, and the CPU-minutes of one seed's updates at the
preset's own recipe ((n_timesteps - learning_starts) / train_freq updates). The env steps, peeks
and acting of a run are not in it (``cost_model.py`` has them).

    python benchmarks/update_variants.py [--presets single-q block-32 fast lean] [--rounds 5] [--json PATH]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch as th
from _report import emit
from train_throughput import build, section_overrides

from sb3_pointcloud.zoo import config_section

ALGO, ENV_ID = "rainbow", "SearchCoverage-v0"


def section(preset: str | None) -> dict:
    return config_section(ALGO, ENV_ID, preset)


def updates_in_run(conf: dict) -> int:
    return int((float(conf["n_timesteps"]) - int(conf["learning_starts"])) // int(conf.get("train_freq", 4)))


def build_variant(conf: dict, warmup: int, seed: int):
    model = build(seed, warmup, section_overrides(conf))
    model.learn(warmup + 1)
    return model


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["single-q", "block-32", "fast", "lean"])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--updates", type=int, default=8, help="updates a round")
    p.add_argument("--warmup", type=int, default=600, help="env steps before the first update")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.rounds < 1 or args.updates < 1:
        raise SystemExit(f"--rounds and --updates must be >= 1, got {args.rounds} and {args.updates}")
    th.set_num_threads(1)
    names = ["default", *args.presets]
    confs = {n: section(None if n == "default" else n) for n in names}
    models = {n: build_variant(c, args.warmup, args.seed) for n, c in confs.items()}
    for n, m in models.items():  # warm the allocator and the kept neighbours
        for _ in range(3):
            m.train(1, int(confs[n]["batch_size"]))
    times: dict[str, list[float]] = {n: [] for n in names}
    for _ in range(args.rounds):
        for n, m in models.items():
            batch = int(confs[n]["batch_size"])
            t0 = time.thread_time()
            for _ in range(args.updates):
                m.train(1, batch)
            times[n].append((time.thread_time() - t0) / args.updates * 1e3)
    ref = statistics.median(times["default"])
    res = {"threads": 1, "rounds": args.rounds, "updates_a_round": args.updates, "variants": {}}
    for n in names:
        ms, conf = statistics.median(times[n]), confs[n]
        res["variants"][n] = {
            "batch_size": int(conf["batch_size"]), "double_q": bool(conf.get("double_q", True)),
            "ms_per_update": round(ms, 2), "ratio_to_default": round(ms / ref, 3),
            "ms_per_sample": round(ms / int(conf["batch_size"]), 3),
            "updates_in_run": updates_in_run(conf),
            "update_cpu_min_a_seed": round(ms * updates_in_run(conf) / 60e3, 2),
            "ms_per_update_rounds": [round(t, 2) for t in times[n]],
        }
    emit(res, args.json)
    return res


if __name__ == "__main__":
    main()
