#!/usr/bin/env bash
# Create .venv and install sb3_clwpo with its test extra. Idempotent; safe to run on a fresh machine.
# torch==2.13.0 goes first: on these machines it is a local CPU build, while a bare `torch`
# requirement would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "torch==2.13.0"
.venv/bin/python -m pip install --quiet -e ".[tests]"
