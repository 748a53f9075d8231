#!/usr/bin/env bash
# The `cpu` protocol's CLWPO rows with the current defaults (attention critics, pistonball's update_boost), written
# beside the protocol's folder until every row is in: TASKS="pistonball_5 cooperative_pong" SEEDS="0 1 2". A cut-off
# run resumes from its checkpoint. Run from the repository root; one training at a time.
set -euo pipefail
folder=benchmarks/results/clwpo_cost/cpu_rerun
mkdir -p "$folder"
for task in ${TASKS:-pistonball_5}; do
    for seed in ${SEEDS:-0 1 2}; do
        python -m sb3_clwpo.experiments train --algo clwpo --task "$task" --seed "$seed" --episodes 1000 \
            --log-folder "$folder" --no-progress-bar --checkpoint-minutes 10 >> "$folder/clwpo_${task}_s$seed.log" 2>&1
    done
done
