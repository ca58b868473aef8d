#!/usr/bin/env bash
# Run issue 23's ablation queue on SLOTS parallel workers (one thread each), in the order given:
#   SLOTS=2 nohup nice bash scripts/cloud_queue.sh base:0 peek:0 base:1 ... > logs/cloud_queue.log 2>&1 &
# Each worker takes the next (variant:seed) not yet claimed; rerun the same command to resume.
set -uo pipefail
cd "$(dirname "$0")/.."
SLOTS=${SLOTS:-2}
mkdir -p logs/cloud_ablation
claim_dir=$(mktemp -d logs/cloud_ablation/.claims-XXXX)
worker() {
    for job in "$@"; do
        mkdir "$claim_dir/$job" 2>/dev/null || continue  # atomic claim
        v=${job%%:*}; s=${job##*:}
        echo "$(date +%T) start $v seed $s"
        bash scripts/cloud_ablation.sh "$v" "$s" > "logs/cloud_ablation/$v-seed$s.log" 2>&1 \
            && echo "$(date +%T) done $v seed $s" || echo "$(date +%T) FAILED $v seed $s"
    done
}
for _ in $(seq "$SLOTS"); do worker "$@" & sleep 5; done
wait
rm -rf "$claim_dir"
