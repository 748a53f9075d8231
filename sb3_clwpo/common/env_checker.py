"""
Checks of the envs users pass: a PettingZoo ``ParallelEnv`` that ``make_vec_env`` can vectorise, and a
``MultiAgentVecEnv`` where an algorithm needs one, each with an error that says how to build the right thing.
"""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import AECEnv, ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize

from sb3_clwpo.common.vec_env import MultiAgentLayout, MultiAgentVecEnv


def is_image_space(space: spaces.Space) -> bool:
    """RGB/gray pixel frames (not small grids such as pursuit's 7x7x3 view)."""
    return (
        isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) in (2, 3) and min(space.shape[:2]) >= 32
    )


def check_parallel_env(env: Any, source: str) -> ParallelEnv:
    if isinstance(env, AECEnv):
        raise TypeError(
            f"{source} returned an AEC env ({type(env).__name__}); a PettingZoo ParallelEnv is needed. "
            "Use the module's `parallel_env()` constructor or wrap it with "
            "`pettingzoo.utils.conversions.aec_to_parallel`."
        )
    if isinstance(env, gym.Env | VecEnv):
        raise TypeError(
            f"{source} returned a single-agent {type(env).__name__}; sb3_clwpo needs a multi-agent PettingZoo "
            "ParallelEnv. For single-agent tasks use stable_baselines3 directly."
        )
    if not (hasattr(env, "possible_agents") and hasattr(env, "observation_space") and hasattr(env, "step")):
        raise TypeError(
            f"{source} returned {type(env).__name__}, which is not a PettingZoo ParallelEnv "
            "(it needs `possible_agents`, `observation_space(agent)`, `action_space(agent)`, `reset`, `step`)."
        )
    agents = list(env.possible_agents)
    if len(agents) < 2:
        raise ValueError(f"{source} has {len(agents)} agent(s); multi-agent algorithms need at least 2.")
    for kind in ("observation_space", "action_space"):
        first = getattr(env, kind)(agents[0])
        for agent in agents[1:]:
            if getattr(env, kind)(agent) != first:
                pad = "pad_observations_v0" if kind == "observation_space" else "pad_action_space_v0"
                raise ValueError(
                    f"Heterogeneous agents: {kind}({agent!r}) = {getattr(env, kind)(agent)} differs from "
                    f"{kind}({agents[0]!r}) = {first}. All agents must share spaces; pad them with "
                    f"`supersuit.{pad}`."
                )
    action_space = env.action_space(agents[0])
    if not isinstance(action_space, spaces.Discrete | spaces.Box):
        raise TypeError(f"Unsupported action space {action_space}: sb3_clwpo supports Discrete and Box actions.")
    return env


def check_multi_agent_env(env: Any) -> MultiAgentVecEnv:
    """
    The ``MultiAgentVecEnv`` that ``env`` is or that SB3 ``VecEnvWrapper``s (``VecNormalize``, ``VecMonitor``,
    ``VecFrameStack``...) wrap; otherwise an error that says how to build one.
    """
    if isinstance(env, MultiAgentVecEnv):
        return env
    if isinstance(env, VecEnvWrapper):
        _check_wrapper(env)
        return check_multi_agent_env(env.venv)
    if isinstance(env, str):
        raise TypeError(f"Got the string {env!r}; build the env first: `env = sb3_clwpo.make_vec_env({env!r})`.")
    if isinstance(env, ParallelEnv | AECEnv):
        raise TypeError(
            f"Got a raw PettingZoo {type(env).__name__}; wrap it with `sb3_clwpo.make_vec_env(lambda: env_fn.parallel_env())`."
        )
    if isinstance(env, gym.Env):
        raise TypeError(
            f"Got a single-agent gymnasium env ({type(env).__name__}); sb3_clwpo algorithms are multi-agent. "
            "Use a PettingZoo ParallelEnv through `sb3_clwpo.make_vec_env`, or stable_baselines3 for single-agent tasks."
        )
    if isinstance(env, VecEnv):
        raise TypeError(
            f"Got a {type(env).__name__} without the multi-agent layout (n_agents, n_copies, agent_ids). "
            "Build the env with `sb3_clwpo.make_vec_env(task)` instead of SuperSuit's or SB3's vec env constructors."
        )
    raise TypeError(f"Expected a MultiAgentVecEnv from `sb3_clwpo.make_vec_env`, got {type(env).__name__}.")


def _check_wrapper(env: VecEnvWrapper) -> None:
    # VecNormalize reports float32 observations once it normalises them: read the dtype of the env it wraps.
    if isinstance(env, VecNormalize) and env.norm_obs and env.venv.observation_space.dtype == np.uint8:
        raise ValueError(
            "VecNormalize(norm_obs=True) would turn the pixel observations into floats that the CNN encoders do not "
            "expect (they scale the uint8 frames themselves): wrap the env with VecNormalize(env, norm_obs=False) to "
            "normalise rewards only."
        )


def multi_agent_layout(env: VecEnv) -> MultiAgentLayout:
    """
    The layout of ``env`` (a ``MultiAgentVecEnv``, possibly inside SB3 ``VecEnvWrapper``s): the agents and copies of
    the multi-agent env inside, with the spaces of the outermost env (what the algorithm sees, e.g. after
    ``VecFrameStack``).
    """
    inner = check_multi_agent_env(env).layout()
    return inner._replace(observation_space=env.observation_space, action_space=env.action_space)
