#!/usr/bin/env bash
# After screen 7 (2026-12-24): this machine ran the default's seed 0 2.2x faster at 19:10 than during screen 6
# (the same episodes; the target after 60.4 s against 135.4 s), so screen 6's CLWPO-PPO wall-clock ratio may carry
# the drift. The default CLWPO's seeds 1-2 and SB3 PPO's seeds 0-2 again, interleaved, for a same-time comparison.
set -euo pipefail
run() {
    python -m sb3_clwpo.experiments train --algo "$1" --task pistonball_5 --seed "$2" --episodes 300 \
        --log-folder "benchmarks/results/archive/clwpo_speed_screen/$3" --no-progress-bar
}
run ppo 0 9_ppo_rerun
run clwpo 1 9_default_bf16_rerun
run ppo 1 9_ppo_rerun
run clwpo 2 9_default_bf16_rerun
run ppo 2 9_ppo_rerun
