#!/usr/bin/env bash
# The speed screen 6 (2026-12-24; AMD EPYC with AVX512-BF16, no AMX, bf16 autocast as `mixed_precision: auto`
# picks there): two ways to the pistonball_5 target sooner in wall-clock at the default's encoder work per env step.
#   7_batch_32_train_freq_8: 32 windows every 8 env steps of the 4 copies, imagination from 128 of their states: the
#     default's replay ratio and imagination share, half the updates. On this CPU in bf16 an update of 32 windows
#     took 1.57x one of 16 (0.78x the time per window) in a first timing, 1.83-1.84x later
#     (benchmarks/profiling/update_batch.py), against 1.89x on the AVX2 CPU in fp32 (screen 3).
#   8_seq_len_32_batch_8: 8 windows of 32 steps, the default's frames per update. The ablations screen's T = 32 (16
#     windows, twice the frames) learnt faster per episode than T = 16 on both seeds (benchmarks/results/ablations).
#   6_default_bf16: the shipped settings, rerun here so that every arm's wall-clock comes from the same CPU.
# pistonball_5 seeds 0-2 at 300 episodes, the arms interleaved per seed. One training at a time; run from the
# repository root.
set -euo pipefail
screen() {
    local arm=$1 seed=$2; shift 2
    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed "$seed" --episodes 300 \
        --log-folder "benchmarks/results/archive/clwpo_speed_screen/$arm" --no-progress-bar "$@"
}
for seed in 0 1 2; do
    screen 6_default_bf16 "$seed"
    screen 7_batch_32_train_freq_8 "$seed" --hyperparams batch_size:32 train_freq:8 imagination_batch_size:128
    screen 8_seq_len_32_batch_8 "$seed" --hyperparams seq_len:32 batch_size:8
done
