#!/usr/bin/env bash
# One arm of a screen, for the screen scripts under benchmarks/results/ to source. `screen_setup FOLDER ALGO TASK SEED
# EPISODES` names the screen (SEED=n and EPISODES=n in the environment override the last two); then
# `screen_arm NAME [KEY:VALUE ...]` trains the arm into FOLDER/NAME (its log beside it) with those --hyperparams
# overrides, and returns at once where the run is done or ARMS="..." leaves the arm out. A cut-off run resumes from
# its checkpoint.
screen_setup() {
    folder=$1 algo=$2 task=$3 seed=${SEED:-$4} episodes=${EPISODES:-$5}
    mkdir -p "$folder"
}
screen_arm() {
    local arm=$1; shift
    if [ -n "${ARMS:-}" ] && [[ " $ARMS " != *" $arm "* ]]; then return; fi
    local csv="$folder/$arm/$algo/$task/seed_$seed/episodes.csv"
    if [ -f "$csv" ] && [ "$(($(wc -l < "$csv") - 1))" -ge "$episodes" ]; then return; fi  # done: a rerun skips it
    python -m sb3_clwpo.experiments train --algo "$algo" --task "$task" --seed "$seed" --episodes "$episodes" \
        --log-folder "$folder/$arm" --no-progress-bar --checkpoint-minutes 10 ${1:+--hyperparams "$@"} \
        >> "$folder/${arm}_s$seed.log" 2>&1
}
