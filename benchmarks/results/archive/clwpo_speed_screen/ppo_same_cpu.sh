#!/usr/bin/env bash
# The wall-clock target (CLWPO at most SB3 PPO's time to the pistonball_5 target) needs both on one CPU: the
# `cpu` protocol's PPO rows ran on other machines. SB3 PPO (shared parameters) at the `cpu` protocol's settings,
# pistonball_5 seeds 0-2, 300 episodes (its rows reached the 31-step target at episodes 163-255). 2026-12-23, AMD
# EPYC with AVX2 only, fp32, one job at a time; run from the repository root.
set -euo pipefail
for seed in 0 1 2; do
    python -m sb3_clwpo.experiments train --algo ppo --task pistonball_5 --seed "$seed" --episodes 300 \
        --log-folder benchmarks/results/archive/clwpo_speed_screen/ppo_same_cpu --no-progress-bar
done
