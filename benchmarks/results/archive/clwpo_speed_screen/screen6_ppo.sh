#!/usr/bin/env bash
# SB3 PPO (the experiments' `ppo`, SuperSuit parameter sharing) on pistonball_5 seeds 0-2 at 300 episodes, right
# after screen6.sh on the same machine, so that wall-clock to the 31-step target compares with its arms (2026-12-24:
# this CPU ran the same CLWPO seed-0 run 2.3x slower than on 2026-12-24). Run from the repository root.
set -euo pipefail
for seed in 0 1 2; do
    python -m sb3_clwpo.experiments train --algo ppo --task pistonball_5 --seed "$seed" --episodes 300 \
        --log-folder benchmarks/results/archive/clwpo_speed_screen/6_ppo_same_cpu --no-progress-bar
done
