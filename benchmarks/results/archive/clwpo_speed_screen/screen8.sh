#!/usr/bin/env bash
# Screen 8 (2026-12-24, the 2-core AMD EPYC with AVX512-BF16, bf16 as `mixed_precision: auto` picks): the speed work's
# third target again, a second same-time measurement after 2026-12-24's (screen7_rerun.sh: 1.03x). The default
# CLWPO and SB3 PPO on pistonball_5, seeds 0-2, 300 episodes, interleaved run by run. CLWPO's numerics have not
# changed since 2026-12-24, so its episodes should repeat 9_default_bf16_rerun's exactly. One training at a time;
# run from the repository root.
set -euo pipefail
run() {
    python -m sb3_clwpo.experiments train --algo "$1" --task pistonball_5 --seed "$2" --episodes 300 \
        --log-folder "benchmarks/results/archive/clwpo_speed_screen/$3" --no-progress-bar
}
for seed in 0 1 2; do
    run clwpo "$seed" 10_default_bf16_rerun2
    run ppo "$seed" 10_ppo_rerun2
done
