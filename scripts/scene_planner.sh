#!/usr/bin/env bash
# One seed of a scene's shipped section (zoo_configs/rainbow.yml: its n_timesteps and callbacks), trained, then
# played on the protocol (100 layouts x 100 steps, reset(seed=0..99)) plainly and through the seen-map planner
# (`evaluate --plan`), each under /usr/bin/time. Issue 44's "other scenes" runs:
#   nohup nice bash scripts/scene_planner.sh Clutter 0 > logs/planner_Clutter0.log 2>&1 &
# then `python scripts/seed_table.py runs/scene_planner/Clutter/plan_seed{0,1,2}`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
SCENE=${1:?usage: scene_planner.sh SCENE [SEED] (SCENE: Clutter, MultiRoom)}
S=${2:-0}
ENV_ID=SearchCoverage-$SCENE-v0
out=runs/scene_planner/$SCENE
run=$out/seed$S
mkdir -p "$run"
OMP_NUM_THREADS=1 /usr/bin/time -o "$run/cpu.txt" -f '%U %S %e' $PY -m sb3_pointcloud train --algo rainbow --env "$ENV_ID" \
    -f "$run" --seed "$S" --num-threads 1 > "$run/train.log" 2>&1
zip=$(ls -v "$run/rainbow/${ENV_ID}_"*/"$ENV_ID.zip" | tail -n 1)
cp "$zip" "$out/${SCENE}_seed$S.zip"  # a short, distinct agent label
OMP_NUM_THREADS=1 $PY -m sb3_pointcloud evaluate --agents "$out/${SCENE}_seed$S.zip" --env "$ENV_ID" --episodes 100 \
    --steps 100 --seed 0 --out "$out/plain_seed$S" --no-progress --overwrite > "$run/eval_plain.log" 2>&1
OMP_NUM_THREADS=1 /usr/bin/time -o "$run/plan_cpu.txt" -f '%U %S %e' $PY -m sb3_pointcloud evaluate \
    --agents "$out/${SCENE}_seed$S.zip" --env "$ENV_ID" --plan --episodes 100 --steps 100 --seed 0 \
    --out "$out/plan_seed$S" --no-progress --overwrite > "$run/eval_plan.log" 2>&1
echo "done: $out/plain_seed$S, $out/plan_seed$S"
