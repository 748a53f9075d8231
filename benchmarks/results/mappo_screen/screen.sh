#!/usr/bin/env bash
# MAPPO's pixel-default screen: one variant on seed 0 of each TASK:EPISODES, one training at a time.
# Usage: [SEED=0] bash screen.sh VARIANT pistonball_5:300[,cooperative_pong:500] [KEY:VALUE ...]
set -euo pipefail
cd "$(dirname "$0")/../../.."
variant=$1; jobs=$2; shift 2
out=benchmarks/results/mappo_screen/$variant
for job in ${jobs//,/ }; do
    .venv/bin/python -m sb3_clwpo.experiments train --algo mappo --task "${job%%:*}" --seed "${SEED:-0}" --episodes "${job##*:}" \
        --log-folder "$out" --no-progress-bar ${@:+--hyperparams "$@"} >> "$out.log" 2>&1
done
