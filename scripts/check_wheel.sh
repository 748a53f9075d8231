#!/usr/bin/env bash
# Build the wheel and sdist, install the wheel in a fresh venv (torch==2.13.0 first, as scripts/setup.sh does),
# and run the quickstart's imports and a 100-step CLWPO learn from outside the source tree.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bash scripts/setup.sh
.venv/bin/python -m pip install --quiet build
.venv/bin/python -m build --outdir "$work/dist" . > "$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
ls "$work"/dist/*.whl "$work"/dist/*.tar.gz > /dev/null
"$PYTHON" -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet --upgrade pip
"$work/venv/bin/python" -m pip install --quiet "torch==2.13.0"
"$work/venv/bin/python" -m pip install --quiet "$work"/dist/*.whl
cd "$work"
"$work/venv/bin/python" - <<'PY'
import importlib.resources
import pathlib

import sb3_clwpo
from sb3_clwpo import CLWPO, MASAC, TeamEvalCallback, evaluate_team_policy, make_vec_env

assert "site-packages" in pathlib.Path(sb3_clwpo.__file__).as_posix(), sb3_clwpo.__file__
files = importlib.resources.files("sb3_clwpo.experiments")
for name in ("hyperparams/clwpo.yml", "protocols/cpu.yml"):
    assert files.joinpath(name).is_file(), f"{name} is missing from the wheel"
for room in ("runs", "results", "figures", "probe"):
    assert files.joinpath(room, "__init__.py").is_file(), f"the sub-package experiments.{room} is missing from the wheel"
env = make_vec_env("pistonball_5", n_envs=1, seed=0, image_size=36, max_cycles=15)
small = {"embed_dim": 16, "hidden_dim": 16, "local_dim": 8, "global_dim": 8, "mlp_dim": 32, "net_arch": [32]}
model = CLWPO("CnnPolicy", env, learning_starts=50, batch_size=4, seq_len=4, buffer_size=500, policy_kwargs=small, seed=0)
model.learn(100)
returns, lengths = evaluate_team_policy(model, env, 1)
print(f"wheel {sb3_clwpo.__version__} works: 100-step CLWPO learn, evaluation length {lengths[0]}")
PY
