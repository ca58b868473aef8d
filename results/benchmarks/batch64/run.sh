#!/usr/bin/env bash
# The default network's update (CPU preset + raster_size 27, fp32 + shared kNN, one thread) at
# batch 32 and 64, alternating, 3 rounds: samples/s = batch x updates/s.
set -euo pipefail
cd "$(dirname "$0")/../../.."
FE='{"k": 20, "embed_dim": 32, "block_dims": [64], "attn_dim": 64, "egocentric": true, "raster_size": 27}'
for round in 1 2 3; do
    for b in 32 64; do
        OMP_NUM_THREADS=1 .venv/bin/python benchmarks/learner_update.py --archs Cs32h4 --extractor-kwargs "$FE" \
            --configs fp32+shared_knn --skip-naive --no-cpu-preset --updates 20 --batch "$b" \
            --json "results/benchmarks/batch64/b${b}_round${round}.json"
    done
done
