#!/usr/bin/env bash
# The gain-first test-time rule (evaluate --gain-first POINTS) against plain play, on layouts
# 1000-1029 (not the protocol's 0-99), for the trained seeds of the default (logs/main_seeds/
# seed<S>.zip, from `make train` or scripts/main_seeds.sh). One evaluation per threshold, all
# seeds in it; results/gain_first/<plain|tau<T>>/summary.json. A finished one is skipped.
#   LOGS=logs/main_seeds bash scripts/gain_first_sweep.sh "0 1" "1 4 10"
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
LOGS=${LOGS:-logs/main_seeds}
seeds=${1:-"0 1 2 3 4"}; taus=${2:-"1 4 10"}
zips=(); for s in $seeds; do zips+=("$LOGS/seed$s.zip"); done
for tau in plain $taus; do
    out=results/gain_first/$([ "$tau" = plain ] && echo plain || echo "tau$tau")
    [ -f "$out/summary.json" ] && continue
    rule=(); [ "$tau" != plain ] && rule=(--gain-first "$tau")
    OMP_NUM_THREADS=1 $PY -m sb3_pointcloud evaluate --agents "${zips[@]}" --seed 1000 --episodes 30 --steps 100 \
        --out "$out" --no-progress "${rule[@]}"
done
