#!/usr/bin/env bash
# The speed screen 2 (2026-12-23): leaner heads, fewer FLOPs per update at the same replay ratio. Actors, teammate
# models, critics and values at 128 hidden units instead of 256 (`net_arch`), and a 128-d encoder output instead of
# 256 (`embed_dim`, so every agent's features f = [h, s, e] shrink from 416 to 288 dims and the critics' joint input
# with them): one pistonball_5 update 0.82 -> 0.49 s, one pong update 0.48 -> 0.37 s (interleaved on one model
# each, this CPU). Screen: pistonball_5 seeds 0-2 at 300 episodes, cooperative pong seed 0 at 500, against the
# cpu rows' first 300 / 500 episodes. One training at a time; run from the repository root.
set -euo pipefail
screen() {
    local task=$1 seed=$2 episodes=$3; shift 3
    python -m sb3_clwpo.experiments train --algo clwpo --task "$task" --seed "$seed" --episodes "$episodes" \
        --log-folder benchmarks/results/archive/clwpo_speed_screen/2_lean_heads --no-progress-bar --hyperparams "$@"
}
LEAN='policy_kwargs:{"net_arch": [128, 128], "embed_dim": 128}'
for seed in 0 1 2; do screen pistonball_5 "$seed" 300 "$LEAN"; done
screen cooperative_pong 0 500 "$LEAN"
