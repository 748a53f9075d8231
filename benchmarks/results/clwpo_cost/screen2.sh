#!/usr/bin/env bash
# Screen 2 of the CLWPO-cost question: where the update work pays, and the temperatures' units. CLWPO on
# pistonball_5 seed 0, 100 episodes: the attention-critic defaults against five independent changes, one each:
# 4x the updates right after learning_starts, falling to 1x over 20000 agent-steps; 300 world-model-only updates
# before the first full one; half of each batch from each copy's newest 1000 windows; learning_starts 2000
# instead of 5000; temperatures in units of each agent's action gap. Run from the repository root (SEED=n for
# another seed, ARMS="0_default 1_update_boost" for some arms only); one training at a time.
set -euo pipefail
folder=benchmarks/results/clwpo_cost/screen2
seed=${SEED:-0}
run() {  # arm name, then --hyperparams overrides
    local arm=$1; shift
    if [ -n "${ARMS:-}" ] && [[ " $ARMS " != *" $arm "* ]]; then return; fi
    local csv="$folder/$arm/clwpo/pistonball_5/seed_$seed/episodes.csv"
    if [ -f "$csv" ] && [ "$(($(wc -l < "$csv") - 1))" -ge 100 ]; then return; fi  # done: a rerun skips it
    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed "$seed" --episodes 100 \
        --log-folder "$folder/$arm" --no-progress-bar --checkpoint-minutes 10 ${1:+--hyperparams "$@"} \
        >> "$folder/${arm}_s$seed.log" 2>&1
}
mkdir -p "$folder"
run 0_default
run 1_update_boost "update_boost:[4, 20000]"
# Arms 2 (world_model_pretraining:300) and 3 (replay_buffer_kwargs recent_fraction 0.5, recent_rows 1000) ran at
# commit 6b9173e; their options are removed since (docs/experiments.md#where-the-update-work-pays).
run 4_learning_starts_2000 "learning_starts:2000"
# Arm 5 (gap_scaled_temperature:true) ran at commit b420eb5; the option is removed since.
