#!/usr/bin/env bash
# The test command of the README: set up, lint, type-check, run the default (not slow) tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check sb3_clwpo tests benchmarks examples
.venv/bin/mypy sb3_clwpo
.venv/bin/python -m pytest -m "not slow" --timeout 600 -q "$@"
