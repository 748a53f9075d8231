"""The README's Python examples run as written, with their training budgets cut to a few hundred steps."""

import re
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecNormalize

from sb3_clwpo import MASAC

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_code() -> str:
    """The README's ``python`` blocks in order, joined: later blocks use the names that earlier ones define."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README has no python examples"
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
    # What the examples save, and the last one's model on its reloaded, frozen VecNormalize env.
    assert (tmp_path / "masac_pistonball.zip").exists() and (tmp_path / "vec_normalize.pkl").exists()
    returns, lengths = namespace["returns"], namespace["lengths"]
    assert isinstance(returns, np.ndarray) and isinstance(lengths, np.ndarray)
    assert returns.shape == lengths.shape == (10,) and (lengths > 0).all()
    model, env = namespace["model"], namespace["env"]
    assert isinstance(model, MASAC) and isinstance(env, VecNormalize) and model.get_env() is not None
    actions, _ = model.predict(env.reset(), deterministic=True)
    assert np.asarray(actions).shape[0] == env.num_envs
