"""
``make_vec_env``: a registered task or any ``ParallelEnv`` factory, ``n_envs`` times, as a ``MultiAgentVecEnv``
(as SB3's ``common/env_util.py`` builds its vec envs).

Pipeline: PettingZoo ``ParallelEnv`` -> ``KeepDepartedAgents`` (agents that leave mid-episode, ``agent_exits.py``)
-> SuperSuit ``color_reduction_v0`` / ``resize_v1`` / ``frame_stack_v1`` / ``dtype_v0`` ->
``pettingzoo_env_to_vec_env_v1`` -> ``concat_vec_envs_v1`` -> ``MultiAgentVecEnv``. The flat SB3 index is
``copy * n_agents + agent`` (copy-major, agent order = ``possible_agents``).
"""

import warnings
from typing import Any

import numpy as np
import supersuit as ss
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

from sb3_clwpo.common.agent_exits import KeepDepartedAgents
from sb3_clwpo.common.env_checker import check_parallel_env, is_image_space
from sb3_clwpo.common.tasks import TASKS, ParallelEnvFactory, without_dropped_frames
from sb3_clwpo.common.vec_env import MultiAgentVecEnv


def _max_cycles(env: ParallelEnv) -> int | None:
    """The PettingZoo time limit: on the raw env (pistonball) or on its inner game object (pong, pursuit)."""
    raw = env.unwrapped
    for holder in (raw, getattr(raw, "env", None)):
        value = getattr(holder, "max_cycles", None)
        if isinstance(value, int):
            return value
    return None


def _preprocess(env: ParallelEnv, image_size: int, grayscale: bool, frame_stack: int) -> ParallelEnv:
    space = env.observation_space(env.possible_agents[0])
    if is_image_space(space):
        if grayscale and len(space.shape) == 3 and space.shape[-1] == 3:
            env = ss.color_reduction_v0(env, "full")
        env = ss.resize_v1(env, image_size, image_size)
        env = ss.dtype_v0(env, np.uint8)
    elif isinstance(space, spaces.Box) and space.dtype != np.float32:
        env = ss.dtype_v0(env, np.float32)
    # Each agent's frame through the wrappers once per step, not twice: 1.32x the agent-steps/s on pistonball_5, 1.27x
    # on cooperative pong (benchmarks/profiling/env_step.py).
    env = without_dropped_frames(env)
    if frame_stack > 1:
        env = ss.frame_stack_v1(env, frame_stack)
    return env


def make_vec_env(
    task: str | ParallelEnvFactory,
    n_envs: int = 1,
    seed: int | None = None,
    image_size: int = 64,
    grayscale: bool = True,
    frame_stack: int = 1,
    num_cpus: int = 0,
    continuous: bool = False,
    **env_kwargs: Any,
) -> MultiAgentVecEnv:
    """
    Build ``n_envs`` copies of a multi-agent task as one SB3 ``VecEnv`` (see the module docstring).

    :param task: A registry name (``cooperative_pong``, ``pistonball_5``, ``pistonball_6``, ``pistonball``,
        ``pursuit``) or any callable returning a PettingZoo ``ParallelEnv``
    :param n_envs: Number of copies of the multi-agent env (SB3 sees ``n_envs * n_agents`` envs)
    :param seed: If given, the env is seeded with it (copy ``c`` gets ``seed + c``) at the next reset
    :param image_size: Side of the square images that pixel observations are resized to
    :param grayscale: Reduce RGB images to one channel
    :param frame_stack: Number of stacked frames (1: none)
    :param num_cpus: Worker processes for the copies (0 or 1: all in this process)
    :param continuous: Continuous actions (pistonball tasks only); passed to user factories that accept it
    :param env_kwargs: Extra keyword arguments for the PettingZoo env constructor
    :return: The vectorised env
    """
    for name, value, low in (("n_envs", n_envs, 1), ("image_size", image_size, 1), ("frame_stack", frame_stack, 1),
                             ("num_cpus", num_cpus, 0)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            kind = type(value).__name__
            raise ValueError(f"{name} must be an int >= {low}, got {value!r} ({kind}); pass e.g. {name}={max(low, 1)}.")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0):
        raise ValueError(f"seed must be None or an int >= 0 (numpy and gymnasium seeds are unsigned), got {seed!r}.")
    if isinstance(task, str):
        if task not in TASKS:
            raise ValueError(f"Unknown task {task!r}. Known tasks: {sorted(TASKS)}; or pass a ParallelEnv factory.")
        factory, name = TASKS[task], task
        kwargs = {"continuous": continuous, **env_kwargs}
    elif callable(task):
        factory, name = task, getattr(task, "__name__", type(task).__name__)
        kwargs = {"continuous": continuous, **env_kwargs} if continuous else dict(env_kwargs)
    else:
        raise TypeError(f"task must be a registry name or a callable returning a ParallelEnv, got {type(task).__name__}.")

    env = check_parallel_env(factory(**kwargs), f"Task {name!r}")
    agent_ids = list(env.possible_agents)
    max_cycles = _max_cycles(env)
    if isinstance(env.observation_space(agent_ids[0]), spaces.Box):
        # Agents that leave mid-episode stay in the team with blank observations until it ends (agent_exits.py).
        env = KeepDepartedAgents(env)
    env = _preprocess(env, image_size, grayscale, frame_stack)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        markov = ss.pettingzoo_env_to_vec_env_v1(env)
        venv = ss.concat_vec_envs_v1(markov, n_envs, num_cpus=num_cpus, base_class="gymnasium")
    vec_env = MultiAgentVecEnv(venv, len(agent_ids), agent_ids, name, max_episode_steps=max_cycles)
    if seed is not None:
        vec_env.seed(seed)
    return vec_env
