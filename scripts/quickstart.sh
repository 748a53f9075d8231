#!/usr/bin/env bash
# The main job of the README: set up, train MASAC on pistonball_5 briefly, print a team evaluation.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python examples/quickstart.py "$@"
