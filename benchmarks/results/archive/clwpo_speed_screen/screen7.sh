#!/usr/bin/env bash
# Screen 7 (2026-12-24, the machine of screen 6): T = 32 with the default's 16 windows on pistonball_5, the candidate
# default from the ablations screen (benchmarks/results/ablations: on pistonball_6 it learnt faster per episode than
# T = 16 on both seeds, at twice the frames per update). Against screen 6's 6_default_bf16 runs (same machine, same
# hour), pistonball_5 seeds 0-2 at 300 episodes, bf16 as `mixed_precision: auto` picks here. One training at a
# time; run from the repository root.
set -euo pipefail
for seed in 0 1 2; do
    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed "$seed" --episodes 300 \
        --log-folder benchmarks/results/archive/clwpo_speed_screen/9_seq_len_32 --no-progress-bar --hyperparams seq_len:32
done
# The default's seed 0 again right after: this machine's speed drifted within the hour (screen 6's default seed 0
# took 264.1 s for the same episodes), so the wall-clock of the T = 32 runs compares with this rerun.
python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed 0 --episodes 300 \
    --log-folder benchmarks/results/archive/clwpo_speed_screen/9_default_bf16_rerun --no-progress-bar
