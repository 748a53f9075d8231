#!/usr/bin/env bash
# Screen 4 of why MAMBA does not learn at the `cpu` sizes: a world model that learns the scene. In screen 3 every
# arm's KL fell to 0.00 nats within 100 updates (the posterior says nothing the prior does not: the latents carry
# no ball), the reconstruction stalled at about 20 (about what a frame without the ball costs) and the reward loss
# at the rewards' variance; the world model took one step per update, 150 in 300 episodes, where the reference takes
# 15 per actor step (MODEL_EPOCHS 60 to EPOCHS 4). Pistonball_5 seed 1, 300 episodes, screen 3's sizes (its
# baseline, 32 windows of 20 steps: 116.68), against: one free nat per latent (DreamerV3's floor under each KL side,
# so the posterior may carry what the prior cannot yet predict), the same with a 5-step horizon, and the same rows as
# four steps of 8 windows (`world_model_gradient_steps=4`) instead of one of 32. Run from the repository root
# (SEED=n for another seed, ARMS="..." for some arms only); one training at a time.
set -euo pipefail
sizes=(seq_len:20 imagination_batch_size:64 "train_freq:[2, episode]" gradient_steps:1)
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/archive/mamba_screen/screen4 mamba pistonball_5 1 300
screen_arm 1_free_nats_1 "${sizes[@]}" batch_size:32 world_model_gradient_steps:1 free_nats:1
screen_arm 2_free_nats_1_horizon_5 "${sizes[@]}" batch_size:32 world_model_gradient_steps:1 free_nats:1 horizon:5
screen_arm 3_free_nats_1_steps_4x8 "${sizes[@]}" batch_size:8 world_model_gradient_steps:4 free_nats:1
