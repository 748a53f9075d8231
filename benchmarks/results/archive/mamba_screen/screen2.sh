#!/usr/bin/env bash
# Screen 2 of why MAMBA does not learn at the `cpu` sizes (screen.sh is the first): pistonball_5 seed 0, 300
# episodes, at the `cpu` protocol's MAMBA sizes (8 windows of 20 steps, imagination from 64 states, one update per
# two episodes) against independent changes, one each: one set of weights for every agent (the reference's), 32
# windows per world-model batch instead of 8, and the reward head on the symlog scale. The `cpu` rows
# (benchmarks/results/cpu/mamba) are the baseline arm. Run from the repository root (SEED=n for another seed,
# ARMS="..." for some arms only); one training at a time.
set -euo pipefail
cpu_sizes=(batch_size:8 seq_len:20 imagination_batch_size:64 "train_freq:[2, episode]")
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/archive/mamba_screen/screen2 mamba pistonball_5 0 300
screen_arm 1_shared_params "${cpu_sizes[@]}" "policy_kwargs:{share_agent_params: true}"
screen_arm 2_batch_32 "${cpu_sizes[@]}" batch_size:32
# Arm 3 (symlog_rewards:true) ran at commit ff650aa; the option is removed since.
