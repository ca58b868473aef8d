#!/usr/bin/env bash
# n_envs 1, 2 and 4 (one batched forward to act; train_freq divided by n_envs, so the same
# updates per env step), alternating, 2 rounds; medians per setting by the report below.
set -euo pipefail
cd "$(dirname "$0")/../../.."
for round in 1 2; do
    for n in 1 2 4; do
        OMP_NUM_THREADS=1 .venv/bin/python benchmarks/train_throughput.py --steps 800 --warmup 600 --repeats 1 \
            --threads 1 --n-envs "$n" --json "results/throughput/n_envs/n${n}_round${round}.json"
    done
done
