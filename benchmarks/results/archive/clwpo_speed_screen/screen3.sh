#!/usr/bin/env bash
# The speed screen 3 (2026-12-24): fewer updates with the lean heads (the default since screen 2). One update per
# 6 or 8 env steps of the 4 copies instead of 4: 0.67x or half the update cost per env step and the replay ratio
# with it. 32 windows every 8 env steps (the same replay ratio) measured no gain (1.89x the update time,
# benchmarks/results/hardware/throughput/avx2.txt). Screen: pistonball_5 seeds 0-2 at 300 episodes, against the first 300
# episodes of the `cpu` rows (benchmarks/results/cpu/clwpo/pistonball_5). One training at a time; run from the
# repository root.
set -euo pipefail
screen() {
    local arm=$1 task=$2 seed=$3 episodes=$4; shift 4
    python -m sb3_clwpo.experiments train --algo clwpo --task "$task" --seed "$seed" --episodes "$episodes" \
        --log-folder "benchmarks/results/archive/clwpo_speed_screen/$arm" --no-progress-bar --hyperparams "$@"
}
for seed in 0 1 2; do screen 3_lean_train_freq_8 pistonball_5 "$seed" 300 train_freq:8; done
for seed in 0 1 2; do screen 4_lean_train_freq_6 pistonball_5 "$seed" 300 train_freq:6; done
