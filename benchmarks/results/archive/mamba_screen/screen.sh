#!/usr/bin/env bash
# MAMBA screens on pistonball_5 seed 0 at 300 episodes, at the cpu protocol's sizes (its MAMBA group's hyperparams),
# against the first 300 episodes of benchmarks/results/cpu/mamba/pistonball_5/seed_0 (no learning: posterior
# collapse and entropy collapse). One training at a time; run from the repository root.
set -euo pipefail
CPU_SIZES=(batch_size:8 seq_len:20 imagination_batch_size:64 'train_freq:[2, "episode"]')
screen() {
    local name=$1; shift
    python -m sb3_clwpo.experiments train --algo mamba --task pistonball_5 --seed 0 --episodes 300 \
        --log-folder "benchmarks/results/archive/mamba_screen/$name" --no-progress-bar \
        --hyperparams "${CPU_SIZES[@]}" "$@"
}
# 1: DreamerV2's free nats against the KL's collapse, and 10x the entropy bonus against the policy's.
screen 1_free_nats_entropy free_nats:1.0 ent_coef:0.01
