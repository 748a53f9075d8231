#!/usr/bin/env bash
# Screen 3 of the CLWPO-cost question: what makes the first episodes after learning_starts count. CLWPO on
# pistonball_5, 80 episodes (the 50-episode target can only be reached from episode 50 on), at the shipped
# defaults (the cpu_rerun runs are the baseline arm) against independent changes, one each: lambda-returns
# (0.8) along each window for the critics' targets, and 8x instead of 4x the updates after learning_starts.
# Run from the repository root (SEED=n for another seed, ARMS="..." for some arms only); one training at a time.
set -euo pipefail
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/clwpo_cost/screen3 clwpo pistonball_5 0 80
screen_arm 1_critic_lambda_0.8 "critic_lambda:0.8"
screen_arm 2_update_boost_8 "update_boost:[8, 1000]"
