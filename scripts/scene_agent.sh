#!/usr/bin/env bash
# The shipped default agent (zoo_configs/rainbow.yml, the scene's section) trained on another
# scene, then played with the baselines' protocol (100 layouts x 100 steps, reset(seed=0..99),
# plain play), into results/baselines_<SCENE>/rainbow_seed<S>/ so that scripts/scene_baselines.sh
# lists it beside the baselines. Resumable: a killed run goes on from its checkpoint.
#   nohup nice bash scripts/scene_agent.sh MultiRoom 0 > logs/agent_MultiRoom.log 2>&1 &
# PLAN=1 also plays the model through the seen-map planner (`evaluate --plan`) into <out>_plan.
# A variant of the default: TAG names it (the run and results folders get _TAG) and ENV_KWARGS adds
# key:value pairs to the scene's env_kwargs in the YAML (read from it and passed whole, since the
# zoo's --env-kwargs replaces the dict), e.g. TAG=frontier ENV_KWARGS="frontier:True".
# One torch thread by default (THREADS=2 only when nothing else runs: see arch_study.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
SCENE=${1:?usage: scene_agent.sh SCENE [SEED] (SCENE: MultiRoom, Clutter, ...)}
SEED=${2:-0}
EPISODES=${EPISODES:-100}  # the protocol: 100 (fewer only for a smoke test)
THREADS=${THREADS:-1}
ENV_ID=SearchCoverage-$SCENE-v0
# conf EXPR: a Python expression over the scene's section of the shipped YAML (`conf`), printed.
conf() {
    $PY -c 'import sys, yaml; from importlib import resources
conf = yaml.safe_load(open(resources.files("sb3_pointcloud") / "zoo_configs" / "rainbow.yml"))[sys.argv[1]]
print(eval(sys.argv[2]))' "$ENV_ID" "$1"
}
# The scene's shipped n_timesteps (50k for Clutter, 40k for MultiRoom) unless STEPS is given.
STEPS=${STEPS:-$(conf 'int(conf["n_timesteps"])')}
TAG=${TAG:-}
ENV_KWARGS=${ENV_KWARGS:-}
suffix=${TAG:+_$TAG}
if [ -n "$ENV_KWARGS" ] && [ -z "$TAG" ]; then
    echo "ENV_KWARGS=$ENV_KWARGS needs a TAG, so that the variant's runs and results do not mix with the default's" >&2
    exit 2
fi
envkw=()
if [ -n "$ENV_KWARGS" ]; then
    yaml_kw=$(conf '" ".join(f"{k}:{v}" for k, v in conf.get("env_kwargs", {}).items())')
    # shellcheck disable=SC2206  # the pairs are words
    envkw=(--env-kwargs $yaml_kw $ENV_KWARGS)
fi
run=logs/scene_agents/$SCENE$suffix/seed$SEED
# The zoo writes each process's run to a new folder (_1, then _2 for a resumed one ...): the
# newest file of a name across them is the latest checkpoint, or the final model.
latest() { ls -v "$run/rainbow/${ENV_ID}_"*/"$1" 2>/dev/null | tail -n 1; }
out=results/baselines_$SCENE/rainbow${suffix}_seed$SEED
# The training's CPU time (user + system, one line per process: a resumed run adds one), kept
# beside the run: the evaluation below rewrites its output folder, where it is copied after.
cpu=$run/cpu.txt
zip=$(latest "$ENV_ID.zip" || true)
if [ -z "$zip" ]; then
    resume=()
    ckpt=$(latest checkpoint/model.zip || true)
    [ -n "$ckpt" ] && resume=(-i "$ckpt")
    mkdir -p "$run"
    OMP_NUM_THREADS=$THREADS /usr/bin/time -a -o "$cpu" -f '%U %S %e' \
        $PY -m sb3_pointcloud train --algo rainbow --env "$ENV_ID" -n "$STEPS" -f "$run" \
        --eval-freq 10000 --eval-episodes 10 --seed "$SEED" --num-threads "$THREADS" "${resume[@]}" "${envkw[@]}"
    zip=$(latest "$ENV_ID.zip")
fi
dir=$(dirname "$zip")
label=logs/scene_agents/${SCENE}_rainbow${suffix}_seed$SEED.zip  # a short, distinct agent label
cp "$zip" "$label"
OMP_NUM_THREADS=$THREADS $PY -m sb3_pointcloud evaluate --agents "$label" --env "$ENV_ID" \
    --episodes "$EPISODES" --steps 100 --seed 0 --out "$out" --no-progress --overwrite
[ -f "$cpu" ] && cp "$cpu" "$out/cpu.txt"
# PLAN=1: the same model through the seen-map planner too (`evaluate --plan`), into <out>_plan, its CPU beside it.
if [ -n "${PLAN:-}" ]; then
    OMP_NUM_THREADS=$THREADS /usr/bin/time -o "$run/plan_cpu.txt" -f '%U %S %e' $PY -m sb3_pointcloud evaluate \
        --agents "$label" --env "$ENV_ID" --plan --episodes "$EPISODES" --steps 100 --seed 0 --out "${out}_plan" \
        --no-progress --overwrite
    cp "$run/plan_cpu.txt" "${out}_plan/cpu.txt"
fi
# A config that deploys a weight average (callbacks.WeightAverage deploy=...) saves the weights that trained
# beside it: played on the same layouts into <out>_online, the pair of the deployed model.
online=$dir/weight_online.zip
if [ -f "$online" ]; then
    cp "$online" "${label%.zip}_online.zip"
    OMP_NUM_THREADS=$THREADS $PY -m sb3_pointcloud evaluate --agents "${label%.zip}_online.zip" --env "$ENV_ID" \
        --episodes "$EPISODES" --steps 100 --seed 0 --out "${out}_online" --no-progress --overwrite
fi
cp "$dir/evaluations_cpu.json" "$out/" 2>/dev/null || true  # the CPU seconds at each training evaluation
$PY scripts/scene_table.py "results/baselines_$SCENE"
