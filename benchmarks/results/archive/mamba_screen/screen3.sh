#!/usr/bin/env bash
# Screen 3 of why MAMBA does not learn at the `cpu` sizes: what keeps imagination honest. Screen 2's 32-window
# batches learned on seed 0 for 100 episodes, and on seed 1 played worse than a random team while its imagined return
# rose from 5 to 33 and its reward loss stayed at 3-16 (about the rewards' variance): the actor follows a reward head
# that has not fitted. Pistonball_5 seed 1, 300 episodes, the `cpu` sizes with 32 windows per batch (screen2's
# 2_batch_32 seed-1 run is the baseline arm), against one change each: the reward term weighted 10x in the world-model
# loss (the reconstruction, summed over pixels, outweighs it 10-100x), a 5-step imagination horizon instead of 15
# (fewer steps through an unfitted model), advantages without normalisation (the reference on Flatland: an untrained
# model's noise is not blown up to unit scale; the package's MAMBA learning test needs it), and a 5x world-model
# learning rate (1e-3). Run from the repository root
# (SEED=n for another seed, ARMS="..." for some arms only); one training at a time.
set -euo pipefail
sizes=(batch_size:32 seq_len:20 imagination_batch_size:64 "train_freq:[2, episode]")
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/archive/mamba_screen/screen3 mamba pistonball_5 1 300
screen_arm 1_reward_scale_10 "${sizes[@]}" reward_scale:10
screen_arm 2_advantages_unnormalised "${sizes[@]}" advantage_normalization:none
screen_arm 3_horizon_5 "${sizes[@]}" horizon:5
screen_arm 4_world_model_lr_1e-3 "${sizes[@]}" world_model_learning_rate:0.001
