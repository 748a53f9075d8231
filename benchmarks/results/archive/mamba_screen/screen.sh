#!/usr/bin/env bash
# MAMBA screens on pistonball_5 seed 0 at 300 episodes (or $EPISODES), at the cpu protocol's sizes (its MAMBA
# group's hyperparams), against the first 300 episodes of MAMBA's first cpu run (Huber reward head; no learning:
# posterior collapse and entropy collapse), benchmarks/results/archive/cpu_mamba_huber_reward/mamba/pistonball_5/seed_0.
# One training at a time; run from the repository root.
set -euo pipefail
CPU_SIZES=(batch_size:8 seq_len:20 imagination_batch_size:64 'train_freq:[2, "episode"]')
screen() {
    local name=$1; shift
    python -m sb3_clwpo.experiments train --algo mamba --task pistonball_5 --seed 0 --episodes "${EPISODES:-300}" \
        --log-folder "benchmarks/results/archive/mamba_screen/$name" --no-progress-bar \
        --hyperparams "${CPU_SIZES[@]}" "$@"
}
# 1: DreamerV2's free nats against the KL's collapse, and 10x the entropy bonus against the policy's.
screen 1_free_nats_entropy free_nats:1.0 ent_coef:0.01
# 2: the reward head's half squared error in place of the reference's Huber error (a code change at the commit after
# 892b686: the Huber head fitted the median per-step reward, the -0.1 time penalty, so imagination had no reward).
screen 2_mse_reward
# 3: screen 2's reward loss with DreamerV2's free nats (screen 2's KL still fell to 0.002 by episode 250).
screen 3_mse_reward_free_nats free_nats:1.0
# 4-5: the cpu run with the reward fix (benchmarks/results/cpu/mamba/pistonball_5/seed_0) learned to 59 steps by
# episode 300, then its policy entropy fell to 0.05-0.21 nats and its blocks went back to 87-108 while the imagined
# reward stayed mostly positive. Against that collapse, 400 episodes each (both cut once their trend was clear):
# 4: advantages divided by the returns' 5th-95th percentile range (DreamerV3) instead of standardised per update,
# which blows noise up to unit scale when the imagined returns barely differ. Cut at episode 251 (its entropy fell
# faster: 0.15 nats by update 62); the option was removed after it, so this line runs only at 7f8595a's parent.
EPISODES=400 screen 4_mse_percentile_advantages advantage_normalization:percentile
# 5: 10x the entropy bonus. Cut at episode 309.
EPISODES=400 screen 5_mse_entropy ent_coef:0.01
