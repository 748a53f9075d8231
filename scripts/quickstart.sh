#!/usr/bin/env bash
# The main job of the README: set up, train CLWPO on pistonball_5 briefly, compare it with a seeded random team.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python examples/quickstart.py "$@"
