#!/usr/bin/env bash
# Screen 4 of the CLWPO-cost question: what lets a 20-piston team learn. CLWPO on pistonball (20 pistons) seed 0,
# stopped after 75 episodes of a 300-episode run, so that the same command resumes it: one set of
# weights for every agent (encoder, actor and critics, told apart by an id, as MAPPO shares them) against each
# agent's own. The defaults' run and MAPPO's are in ../pistonball20 (MAPPO's 25-episode team returns -6.6, 0.2,
# 11.5, 63.0). Run from the repository root (ARMS="..." for some arms only); one training at a time.
set -euo pipefail
here=benchmarks/results/clwpo_cost
folder=$here/screen4
episodes=75
run() {  # arm name, then --hyperparams overrides
    local arm=$1; shift
    if [ -n "${ARMS:-}" ] && [[ " $ARMS " != *" $arm "* ]]; then return; fi
    local csv="$folder/$arm/clwpo/pistonball/seed_0/episodes.csv"
    if [ -f "$csv" ] && [ "$(($(wc -l < "$csv") - 1))" -ge "$episodes" ]; then return; fi  # done: a rerun skips it
    bash "$here/until.sh" "$episodes" "$csv" python -m sb3_clwpo.experiments train --algo clwpo --task pistonball \
        --seed 0 --episodes 300 --log-folder "$folder/$arm" --no-progress-bar --checkpoint-minutes 10 \
        ${1:+--hyperparams "$@"} >> "$folder/${arm}_s0.log" 2>&1
}
mkdir -p "$folder"
run 1_shared_params "policy_kwargs:{share_agent_params: true}"
