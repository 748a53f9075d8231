#!/usr/bin/env bash
# The learning screen for CLWPO speed changes: pistonball_5 seeds 0-1 at 300 episodes (pong seed 0 at 500
# follows for a change that passes), at the cpu protocol's settings plus one change, against the first 300 episodes
# of the cpu rows (benchmarks/results/cpu/clwpo/pistonball_5/seed_{0,1}: 27.5 / 38.7 mean steps, the 31-step
# target at episodes 109 / 196). One training at a time; run from the repository root.
set -euo pipefail
screen() {
    local name=$1 seed=$2; shift 2
    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed "$seed" --episodes "${EPISODES:-300}" \
        --log-folder "benchmarks/results/archive/clwpo_speed_screen/$name" --no-progress-bar --hyperparams "$@"
}
# 1: half the updates (one per 8 vector steps, i.e. 32 env steps of the 4 copies): half the update cost per env
# step, half the replay ratio (8 sampled steps per env step instead of 16).
# Seed 2 (the cpu row's first 300: 30.8 mean steps, target at episode 111) was added after seeds 0-1 split.
for seed in 0 1 2; do screen 1_train_freq_8 "$seed" train_freq:8; done
# 0: the default (train_freq 4) on this CPU, seed 0, for a same-CPU wall-clock to the target.
screen 0_default 0 train_freq:4
