"""``check_multi_agent_env`` (``common/env_checker.py``): what is accepted and the errors for what is not."""

from collections.abc import Callable
from typing import Any

import gymnasium
import pytest
from pettingzoo.butterfly import pistonball_v6
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_clwpo.common.env_checker import check_multi_agent_env

# --- errors --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: "pistonball_5", r"string 'pistonball_5'.*make_vec_env\('pistonball_5'\)"),
        (lambda: gymnasium.make("CartPole-v1"), r"single-agent gymnasium env.*make_vec_env"),
        (lambda: DummyVecEnv([lambda: gymnasium.make("CartPole-v1")]), r"DummyVecEnv without the multi-agent layout"),
        (lambda: pistonball_v6.parallel_env(n_pistons=3), r"raw PettingZoo.*make_vec_env"),
        (lambda: 3, r"Expected a MultiAgentVecEnv"),
    ],
    ids=["string", "gymnasium_env", "sb3_vec_env", "parallel_env", "other"],
)
def test_check_multi_agent_env_errors(build: Callable[[], Any], match: str) -> None:
    with pytest.raises(TypeError, match=match):
        check_multi_agent_env(build())


def test_check_multi_agent_env_accepts_its_env(make) -> None:
    env = make()
    assert check_multi_agent_env(env) is env
