"""The Python examples of the README and of docs/guide.md run as written, with their training budgets cut to a few
hundred steps."""

import re
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_clwpo import MASAC

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The guide's examples continue the README's (its VecNormalize example wraps the README's MASAC).
EXAMPLES = (README, ROOT / "docs" / "guide.md")


def readme_code() -> str:
    """The ``python`` blocks of ``EXAMPLES`` in order, joined: later blocks use the names that earlier ones define."""
    blocks = []
    for document in EXAMPLES:
        found = re.findall(r"```python\n(.*?)```", document.read_text(), flags=re.S)
        assert found, f"{document.name} has no python examples"
        blocks += found
    return "\n".join(blocks)


def shrunk(code: str) -> str:
    """``code`` with every ``learn(N`` at 600 steps and every ``eval_freq`` at 200, so that it runs in seconds."""
    learn_calls = code.count(".learn(")
    code, replaced = re.subn(r"\.learn\(\d[\d_]*", ".learn(600", code)
    # Every learn call must take a literal budget here, or the test would train for the README's full budget.
    assert replaced == learn_calls > 0, "a README example calls learn without a literal step count"
    return re.sub(r"eval_freq=\d[\d_]*", "eval_freq=200", code)


def test_readme_examples_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    exec(compile(shrunk(readme_code()), str(README), "exec"), namespace)
    # The README's last example: MAMBA's recurrent predict, an action and a state for every agent of every copy.
    mamba_env = namespace["mamba_env"]
    assert isinstance(mamba_env, VecEnv) and namespace["state"] is not None
    assert np.asarray(namespace["actions"]).shape[0] == mamba_env.num_envs
    # What the examples save, and the last one's model on its reloaded, frozen VecNormalize env.
    assert (tmp_path / "masac_pistonball.zip").exists() and (tmp_path / "vec_normalize.pkl").exists()
    returns, lengths = namespace["returns"], namespace["lengths"]
    assert isinstance(returns, np.ndarray) and isinstance(lengths, np.ndarray)
    assert returns.shape == lengths.shape == (10,) and (lengths > 0).all()
    model, env = namespace["model"], namespace["env"]
    assert isinstance(model, MASAC) and isinstance(env, VecNormalize) and model.get_env() is not None
    actions, _ = model.predict(env.reset(), deterministic=True)
    assert np.asarray(actions).shape[0] == env.num_envs
