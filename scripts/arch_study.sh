#!/usr/bin/env bash
# The CPU-scale architecture study (issue 13): the paper's 7 arch strings x 3 seeds, 10k env
# steps per run at the study widths (sb3_pointcloud.study.STUDY_WIDTHS), masked evaluations every
# 1000 steps, the protocol on 30 layouts x 100 steps. Resumable: rerun this script and it takes
# the grid points not yet done (a killed run goes on from its last checkpoint). Several workers
# (machines) can share it with --storage postgresql://... .
#   nohup nice bash scripts/arch_study.sh > logs/arch_study.log 2>&1 &
# One torch thread by default (THREADS=2 on an idle machine): with two threads and any other
# job on a 2-core machine, every parallel op waits for the descheduled thread (see
# docs/results.md, "The architecture study at CPU scale": threads).
#   python -m sb3_pointcloud study-report --study-dir results/arch_study
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OMP_NUM_THREADS=${THREADS:-1} exec $PY -m sb3_pointcloud study --study-dir results/arch_study \
    --archs Cs32h1 Cs32h8 Cs256s128h1 Cs256s128h8 Ss256s128h8 Ss512s512h1 Ss0s0h8 --seeds 0 1 2 \
    -n 10000 -params learning_starts:1000 buffer_size:10000 target_update_interval:500 \
    --eval-freq 1000 --eval-episodes 3 --protocol-episodes 30 --protocol-steps 100 "$@"
