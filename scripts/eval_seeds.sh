#!/usr/bin/env bash
# The protocol (100 layouts x 100 steps, reset(seed=0..99)) on each seed's final model as soon as
# it exists, plain play, then the report against greedy (results/baselines: greedy's trajectories
# do not depend on the observation options, so its committed run is the same as a rerun).
#   bash scripts/eval_seeds.sh 0 1 2
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
for seed in "$@"; do
    zip=logs/main_seeds/seed$seed/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip
    out=results/main_seeds/seed$seed
    [ -f "$out/summary.json" ] && continue
    while [ ! -f "$zip" ]; do sleep 30; done
    cp "$zip" "logs/main_seeds/seed$seed.zip"  # a short, distinct agent label
    OMP_NUM_THREADS=1 $PY -m sb3_pointcloud evaluate --agents "logs/main_seeds/seed$seed.zip" --episodes 100 \
        --steps 100 --out "$out" --no-progress
done
