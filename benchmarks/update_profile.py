"""Where one update's time goes, op by op: torch's profiler over ``--updates`` calls of ``train``.

Builds the shipped default (as ``train_throughput.py`` does), fills ``--warmup`` steps, then
profiles ``train(1, 32)`` (one torch thread) and, for comparison, the same network's no-grad
forward on one sampled batch repeated (the ops alone, without a training step's working set).
Prints the ops by self CPU time, with their input shapes.

    python benchmarks/update_profile.py [--updates 20] [--rows 25]
"""

from __future__ import annotations

import argparse

import torch as th
from torch.profiler import ProfilerActivity, profile
from train_throughput import build


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=20)
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--rows", type=int, default=25)
    args = p.parse_args()
    th.set_num_threads(1)
    model = build(0, args.warmup)
    model.learn(args.warmup + 1)
    for _ in range(5):
        model.train(1, 32)
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(args.updates):
            model.train(1, 32)
    print(f"# {args.updates} updates (train(1, 32))")
    print(prof.key_averages(group_by_input_shape=True).table(sort_by="self_cpu_time_total", row_limit=args.rows,
                                                             max_name_column_width=30, max_shapes_column_width=60))
    data = model.replay_buffer.sample(32, env=model._vec_normalize_env)
    model.policy.set_training_mode(False)
    with th.no_grad():
        for _ in range(3):
            model.q_net.logits(data.observations)
        with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            for _ in range(args.updates):
                model.q_net.logits(data.observations)
    print(f"# {args.updates} no-grad forwards of one batch of 32 (the kNN included: no kept neighbours here)")
    print(prof.key_averages(group_by_input_shape=True).table(sort_by="self_cpu_time_total", row_limit=args.rows,
                                                             max_name_column_width=30, max_shapes_column_width=60))


if __name__ == "__main__":
    main()
