#!/usr/bin/env bash
# The protocol (100 layouts x 100 steps, reset(seed=0..99)) on each seed's final model as soon as
# it exists, plain play, then the report against greedy (results/baselines: greedy's trajectories
# do not depend on the observation options, so its committed run is the same as a rerun).
#   bash scripts/eval_seeds.sh 0 1 2
#   LOGS=logs/cloud_ablation/peek_term_raster OUT=results/main_seeds bash scripts/eval_seeds.sh 0 1 2
# (LOGS/OUT: the runs of another config, laid out as logs/main_seeds: <LOGS>/seed<S>/rainbow/...)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
LOGS=${LOGS:-logs/main_seeds}
OUT=${OUT:-results/main_seeds}
for seed in "$@"; do
    zip=$LOGS/seed$seed/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip
    out=$OUT/seed$seed
    [ -f "$out/summary.json" ] && continue
    while [ ! -f "$zip" ]; do sleep 30; done
    cp "$zip" "$LOGS/seed$seed.zip"  # a short, distinct agent label
    OMP_NUM_THREADS=1 $PY -m sb3_pointcloud evaluate --agents "$LOGS/seed$seed.zip" --episodes 100 \
        --steps 100 --out "$out" --no-progress
done
