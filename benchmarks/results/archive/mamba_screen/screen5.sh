#!/usr/bin/env bash
# Screen 5 of why MAMBA does not learn at the `cpu` sizes: a reward head that can fit pistonball's reward. Every arm of
# screens 3 and 4 kept the reward loss near the rewards' variance, with a 5x world-model learning rate too. Each
# piston sees a strip of the screen, so most pistons' heads cannot see the ball whose motion the shared reward
# measures, while imagination reads the mean of the heads. Pistonball_5 seed 1, 300 episodes, screen 3's sizes with
# its best arm's 5-step horizon (3_horizon_5: 69.51) as the baseline, against: the heads' mean fitted to the team's
# reward (`team_reward=True`, removed after this screen: it ran at commit 4c70660), and two stacked frames (the
# ball's velocity in the observation, as MASAC's and CLWPO's). Run from the repository root (SEED=n for another seed,
# ARMS="..." for some arms only); one training at a time.
set -euo pipefail
sizes=(batch_size:32 seq_len:20 imagination_batch_size:64 "train_freq:[2, episode]" gradient_steps:1
    world_model_gradient_steps:1 horizon:5)
# shellcheck source=benchmarks/screen_arm.sh
source benchmarks/screen_arm.sh
screen_setup benchmarks/results/archive/mamba_screen/screen5 mamba pistonball_5 1 300
screen_arm 1_horizon_5_team_reward "${sizes[@]}" team_reward:true
screen_arm 2_horizon_5_frame_stack_2 "${sizes[@]}" frame_stack:2
