#!/usr/bin/env bash
# The speed screen 5 (2026-12-24): one teammate model per teammate, shared by every agent that models it, instead of
# one per (agent, teammate) pair: n networks instead of n^2, trained on the same (f^j, a^j) with the same loss. With
# two agents (pong) it is the same algorithm; on pistonball_5 the 5 agents share 5 models instead of 20, so the
# adaptive rollout lengths (Eq. 10) read per-teammate errors. Screen: pistonball_5 seeds 0-2 at 300 episodes, against
# the first 300 episodes of the `cpu` rows (benchmarks/results/cpu/clwpo/pistonball_5). One training at a time; run
# from the repository root.
set -euo pipefail
for seed in 0 1 2; do
    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed "$seed" --episodes 300 \
        --log-folder benchmarks/results/archive/clwpo_speed_screen/5_shared_teammates --no-progress-bar
done
