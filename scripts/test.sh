#!/usr/bin/env bash
# The test command of the README: set up, lint, type-check, check the documents, run the default (not slow) tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check sb3_clwpo tests benchmarks examples scripts
.venv/bin/mypy sb3_clwpo scripts/check_docs.py
.venv/bin/python scripts/check_docs.py
.venv/bin/python -m pytest -m "not slow" --timeout 600 -q "$@"
