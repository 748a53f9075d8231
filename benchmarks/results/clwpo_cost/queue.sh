#!/usr/bin/env bash
# Runs the trainings listed in queue.txt one at a time (each line a command, taken from the top), so that one
# training at a time uses the 2 cores and the list can change while it runs. Usage, from the repository root:
#     nohup bash benchmarks/results/clwpo_cost/queue.sh [PID to wait for] &
set -uo pipefail
folder=benchmarks/results/clwpo_cost
[ -n "${1:-}" ] && while kill -0 "$1" 2>/dev/null; do sleep 5; done
while true; do
    line=$(head -n 1 "$folder/queue.txt" 2>/dev/null)
    [ -z "$line" ] && break
    sed -i 1d "$folder/queue.txt"
    echo "$(date -u +%FT%TZ) start: $line" >> "$folder/queue.log"
    bash -c "$line"
    echo "$(date -u +%FT%TZ) end ($?): $line" >> "$folder/queue.log"
done
