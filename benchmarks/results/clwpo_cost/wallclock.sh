#!/usr/bin/env bash
# Wall-clock to pistonball_5's 31-step target on one CPU: CLWPO and MAPPO (the best baseline in episodes) at the
# shipped defaults, seeds 0-2, 120 episodes (past both algorithms' targets in the `cpu` rows), interleaved run by
# run so that the machine's drift within the hour falls on both. One training at a time; run from the repository
# root, then `python -m sb3_clwpo.experiments table --log-folder benchmarks/results/clwpo_cost/wallclock --at 100`.
set -euo pipefail
folder=benchmarks/results/clwpo_cost/wallclock
mkdir -p "$folder"
for seed in 0 1 2; do
    for algo in clwpo mappo; do
        python -m sb3_clwpo.experiments train --algo "$algo" --task pistonball_5 --seed "$seed" --episodes 120 \
            --log-folder "$folder" --no-progress-bar >> "$folder/${algo}_s$seed.log" 2>&1
    done
done
