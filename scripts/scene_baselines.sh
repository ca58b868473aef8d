#!/usr/bin/env bash
# The baselines' protocol (100 layouts x 100 steps, reset(seed=0..99)) on one scene, one agent
# per output folder so a stopped run resumes at the next agent (an agent with a summary.json is
# skipped). Then the markdown table of every agent found under the scene's folder.
#   nohup nice bash scripts/scene_baselines.sh Clutter > logs/baselines_Clutter.log 2>&1 &
#   bash scripts/scene_baselines.sh MultiRoom lawnmower lookahead-2
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
SCENE=${1:?usage: scene_baselines.sh SCENE [AGENT ...] (SCENE: MultiRoom, Clutter, ...)}
shift
AGENTS=("$@")
[ ${#AGENTS[@]} -gt 0 ] || AGENTS=(greedy random frontier lawnmower lookahead-2)
OUT=results/baselines_$SCENE
for agent in "${AGENTS[@]}"; do
    if [ -f "$OUT/$agent/summary.json" ]; then
        echo "$agent: done ($OUT/$agent/summary.json)"
        continue
    fi
    $PY -m sb3_pointcloud evaluate --agents "$agent" --env "SearchCoverage-$SCENE-v0" \
        --episodes 100 --steps 100 --seed 0 --out "$OUT/$agent" --no-progress
done
$PY scripts/scene_table.py "$OUT"
