#!/usr/bin/env bash
# Screen 5 of the CLWPO-cost question: do lambda-return critic targets let a 20-piston team learn? On 20 pistons a
# CLWPO run makes about 8 updates per episode (one per 4 steps of the 4 copies), so one-step targets carry a reward
# back one step per update and the ~100-step horizon of gamma 0.99 stays out of reach in the 75 episodes MAPPO
# needs; lambda-returns along each 16-step window carry it up to 15 steps per update. CLWPO on pistonball seed 0,
# stopped after 75 episodes of a 300-episode run (the same command resumes it), `critic_lambda=0.95` against the
# defaults' and the shared weights' runs (../pistonball20, ../screen4; MAPPO's 25-episode team returns -6.6, 0.2,
# 11.5, 63.0). `critic_lambda` was removed in d9571ff (no gain at 5 pistons), so the arm runs from a worktree of
# 1309aee with that commit's CLWPO and soft-actor-critic changes undone. Arm 2 adds one set of weights for every
# piston (screen4's arm), as MAPPO has both GAE and shared weights. Run from the repository root (ARMS="..." for
# some arms only); one training at a time.
set -euo pipefail
root=$(pwd)
here=$root/benchmarks/results/clwpo_cost
folder=$here/screen5
episodes=${EPISODES:-75}  # EPISODES=n resumes the run to n episodes
code=${CODE:-/tmp/clwpo_screen5}
if [ ! -d "$code" ]; then
    git worktree add --detach "$code" 1309aee
    git -C "$code" show d9571ff -- sb3_clwpo/clwpo/clwpo.py sb3_clwpo/common/soft_actor_critic.py | git -C "$code" apply -R
fi
run() {  # arm name, then --hyperparams overrides
    local arm=$1; shift
    if [ -n "${ARMS:-}" ] && [[ " $ARMS " != *" $arm "* ]]; then return; fi  # ARMS="..." runs those arms only
    local csv="$folder/$arm/clwpo/pistonball/seed_0/episodes.csv"
    if [ -f "$csv" ] && [ "$(($(wc -l < "$csv") - 1))" -ge "$episodes" ]; then return; fi  # done: a rerun skips it
    # From the worktree, so that `python -m` imports its package before the installed one.
    (cd "$code" && bash "$here/until.sh" "$episodes" "$csv" python -m sb3_clwpo.experiments train --algo clwpo \
        --task pistonball --seed 0 --episodes 300 --log-folder "$folder/$arm" --no-progress-bar \
        --checkpoint-minutes 10 --hyperparams "$@") >> "$folder/${arm}_s0.log" 2>&1
}
mkdir -p "$folder"
run 1_critic_lambda_0.95 critic_lambda:0.95
run 2_critic_lambda_shared critic_lambda:0.95 "policy_kwargs:{share_agent_params: true}"
