#!/usr/bin/env bash
# Screen 6 of the CLWPO-cost question: learning from the first episodes. Half MAPPO's 102 episodes means the
# 31-step 50-episode mean by about episode 51; at the defaults (learning_starts 5000 agent-steps) learning starts
# at episode 8-11 (cpu_rerun), and those random episodes average 61-102 steps. Screen 2 found learning_starts 2000
# no faster with one update per 4 env steps; with the 4x update boost after it, now the pistonball default, it is
# untested. CLWPO on pistonball_5, 80 episodes, the shipped defaults (the cpu_rerun runs are the baseline arm)
# against learning_starts 2500, 1000 and 500. Run from the repository root (SEED=n for another seed, ARMS="..." for
# some arms only); one training at a time.
set -euo pipefail
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/clwpo_cost/screen6 clwpo pistonball_5 0 80
screen_arm 1_learning_starts_2500 learning_starts:2500
screen_arm 2_learning_starts_1000 learning_starts:1000
screen_arm 3_learning_starts_500 learning_starts:500
