#!/usr/bin/env bash
# Screen 4 of why MAMBA does not learn at the `cpu` sizes: a world model that learns the scene in the updates it
# gets. In screen 3 every arm's KL (per categorical) fell to 0.00 within 100 updates, so the latents say nothing the
# prior does not, the reconstruction stalled at about 20 (about what a frame without its ball costs) and the reward
# loss at the rewards' variance. A world model that took 150 steps at a learning rate of 2e-4 in 300 episodes (the
# reference takes 15 per actor step: MODEL_EPOCHS 60 to EPOCHS 4) has not learned the ball, and the KL is not what
# stops it (averaged over the 32 categoricals it weighs 32x less than DreamerV2's sum). Pistonball_5 seed 1, 300
# episodes, screen 3's sizes (its baseline, 32 windows of 20 steps: 116.68), against: a 5x world-model learning rate
# (1e-3, screen 3's unrun fourth arm; free), the same with the rows as two steps of 16 windows
# (`world_model_gradient_steps=2`), and the 5x rate with a 5-step horizon. Run from the repository root (SEED=n for
# another seed, ARMS="..." for some arms only); one training at a time.
set -euo pipefail
sizes=(seq_len:20 imagination_batch_size:64 "train_freq:[2, episode]" gradient_steps:1)
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/archive/mamba_screen/screen4 mamba pistonball_5 1 300
screen_arm 1_world_model_lr_1e-3 "${sizes[@]}" batch_size:32 world_model_gradient_steps:1 world_model_learning_rate:0.001
screen_arm 2_lr_1e-3_steps_2x16 "${sizes[@]}" batch_size:16 world_model_gradient_steps:2 world_model_learning_rate:0.001
screen_arm 3_lr_1e-3_horizon_5 "${sizes[@]}" batch_size:32 world_model_gradient_steps:1 world_model_learning_rate:0.001 \
    horizon:5
