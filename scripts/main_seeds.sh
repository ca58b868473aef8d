#!/usr/bin/env bash
# The main job over training seeds: train the shipped Rainbow CPU preset (zoo_configs/rainbow.yml)
# once per seed, one thread each, resumable (a killed seed resumes from its checkpoint). The CPU
# time of each process (user, system, wall seconds; /usr/bin/time) is appended to
# results/main_seeds/training/seed<S>/cpu.txt, with the training evaluations' CPU curve beside it.
#   STEPS=50000 bash scripts/main_seeds.sh 0 1 2   # logs in logs/main_seeds/seed<S>/rainbow/SearchCoverage-v0_1
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
STEPS=${STEPS:-50000}
for seed in "$@"; do
    run=logs/main_seeds/seed$seed
    if [ -f "$run/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip" ]; then
        echo "seed $seed already trained"; continue
    fi
    resume=()
    if [ -f "$run/rainbow/SearchCoverage-v0_1/checkpoint/model.zip" ]; then
        resume=(-i "$run/rainbow/SearchCoverage-v0_1/checkpoint/model.zip")
    fi
    out=results/main_seeds/training/seed$seed
    mkdir -p "$out"
    OMP_NUM_THREADS=1 /usr/bin/time -a -o "$out/cpu.txt" -f '%U %S %e' \
        $PY -m sb3_pointcloud train --algo rainbow --env SearchCoverage-v0 -n "$STEPS" -f "$run" \
        --eval-freq 5000 --eval-episodes 5 --seed "$seed" --num-threads 1 "${resume[@]}"
    cp "$run/rainbow/SearchCoverage-v0_1/evaluations_cpu.json" "$out/"
done
