#!/usr/bin/env bash
# Runs a training command and stops it (SIGTERM: checkpoint, then exit; the same command resumes it) once its
# episodes.csv holds N episodes. Usage: bash until.sh N RUN_FOLDER/episodes.csv command...
set -uo pipefail
n=$1 csv=$2; shift 2
"$@" & pid=$!
while kill -0 "$pid" 2>/dev/null; do
    if [ -f "$csv" ] && [ $(($(wc -l < "$csv") - 1)) -ge "$n" ]; then kill -TERM "$pid"; break; fi
    sleep 10
done
wait "$pid"
