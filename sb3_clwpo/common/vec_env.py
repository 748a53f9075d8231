"""
``MultiAgentVecEnv``: PettingZoo parallel envs (through SuperSuit) as one SB3 ``VecEnv``.

Pipeline: PettingZoo ``ParallelEnv`` -> SuperSuit ``color_reduction_v0`` / ``resize_v1`` /
``frame_stack_v1`` / ``dtype_v0`` -> ``pettingzoo_env_to_vec_env_v1`` -> ``concat_vec_envs_v1`` ->
``MultiAgentVecEnv``. The flat SB3 index is ``copy * n_agents + agent`` (copy-major, agent order =
``possible_agents``).

``MultiAgentVecEnv`` wraps SuperSuit's gymnasium-level concatenated vector env rather than its
``base_class="stable_baselines3"`` wrapper, because that wrapper merges truncation into termination
before we could see it. On top of SuperSuit it fixes what silently corrupts an off-policy learner:

- ``seed`` / ``reset(seed=...)`` work (SuperSuit's SB3 wrapper raises ``AttributeError``);
- a time-limit end sets ``info["TimeLimit.truncated"] = True`` so targets bootstrap there;
- each finished copy reports one team-level ``info["episode"]`` (in the info of its first agent, and as
  ``info["team_episode"]``, which outer SB3 wrappers such as ``VecMonitor`` leave alone);
- copies in different worker processes get distinct seeds (SuperSuit gives worker ``p`` the seed
  ``seed + p`` and its ``j``-th copy ``seed + p + j``, so workers overlap); here copy ``c`` always
  gets ``seed + c``, whatever ``num_cpus`` is;
- ``done`` is team-level: all agents of a copy end together, so episode counters can count copies.

An env may report team metrics beside the return (e.g. pursuit's evaders caught; ``common/team_metrics.py``): a
dict of numbers under ``info["team_metrics"]`` in its step infos. When a copy finishes, the numbers in its first
agent's info on that last step join the team ``episode`` record (``{"r", "l", "t", **metrics}``).
"""

import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn
from supersuit.vector import ConcatVecEnv, ProcConcatVec
from supersuit.vector.multiproc_vec import decompress_info

from sb3_clwpo.common.team_metrics import numeric_team_metrics


class MultiAgentLayout(NamedTuple):
    """What an algorithm needs to know about a multi-agent env; saved with models to check ``load``."""

    task: str
    n_agents: int
    n_copies: int
    agent_ids: tuple[str, ...]
    observation_space: spaces.Space
    action_space: spaces.Space


def channel_first_space(space: spaces.Box) -> spaces.Box:
    """(H, W) -> (1, H, W); (H, W, C) -> (C, H, W): the layout torch convolutions expect."""
    low, high = np.asarray(space.low), np.asarray(space.high)
    if low.ndim == 2:
        low, high = low[None], high[None]
    elif low.ndim == 3:
        low, high = np.moveaxis(low, -1, 0), np.moveaxis(high, -1, 0)
    return spaces.Box(low=low, high=high, dtype=space.dtype)  # type: ignore[arg-type]


class MultiAgentVecEnv(VecEnv):
    """
    A PettingZoo parallel env, ``n_copies`` times, as one SB3 ``VecEnv`` of ``n_copies * n_agents`` envs.

    :param venv: SuperSuit's gymnasium-level vector env (``ConcatVecEnv`` or ``ProcConcatVec``)
        over ``n_copies`` copies of the per-agent ``MarkovVectorEnv``
    :param n_agents: Number of agents per copy
    :param agent_ids: The PettingZoo agent names, in flat-index order
    :param task: Registry name of the task, or the factory's name (saved with models)
    :param max_episode_steps: The env's time limit in steps, when it has one (used to validate ``seq_len``)
    """

    def __init__(
        self,
        venv: ConcatVecEnv | ProcConcatVec,
        n_agents: int,
        agent_ids: Sequence[str],
        task: str,
        max_episode_steps: int | None = None,
    ) -> None:
        self.venv = venv
        self.n_agents = n_agents
        self.n_copies = venv.num_envs // n_agents
        self.agent_ids = tuple(agent_ids)
        self.task = task
        self.max_episode_steps = max_episode_steps
        self.render_mode = getattr(venv, "render_mode", None)
        obs_space = channel_first_space(venv.observation_space)
        super().__init__(venv.num_envs, obs_space, venv.action_space)
        self._episode_returns = np.zeros((self.n_copies, n_agents), dtype=np.float64)
        self._episode_lengths = np.zeros(self.n_copies, dtype=np.int64)
        self._t_start = time.time()
        self._actions: np.ndarray | None = None

    # --- layout -------------------------------------------------------------------------------
    def layout(self) -> MultiAgentLayout:
        return MultiAgentLayout(
            self.task, self.n_agents, self.n_copies, self.agent_ids, self.observation_space, self.action_space
        )

    # --- VecEnv API ---------------------------------------------------------------------------
    def _to_channel_first(self, obs: np.ndarray) -> np.ndarray:
        if obs.ndim == 3:
            return obs[:, None]
        if obs.ndim == 4:
            return np.ascontiguousarray(np.moveaxis(obs, -1, 1))
        return obs

    def reset(self, seed: int | None = None) -> VecEnvObs:  # type: ignore[override]
        """Reset all copies; copy ``c`` gets ``seed + c`` (from ``seed`` here or a prior ``self.seed``)."""
        if seed is not None:
            self.seed(seed)
        base = self._seeds[0]
        if isinstance(self.venv, ProcConcatVec):
            obs, infos = self._reset_workers(base)
        else:
            obs, infos = self.venv.reset(seed=base)
        self._reset_seeds()
        self.reset_infos = list(infos)
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        return self._to_channel_first(obs)

    def _reset_workers(self, seed: int | None) -> tuple[np.ndarray, list[dict[str, Any]]]:
        # Each worker's ConcatVecEnv seeds its j-th copy with (received seed + j); sending a worker the
        # index of its first copy makes copy c get seed + c, exactly as with num_cpus=0.
        venv: Any = self.venv
        for pipe, start in zip(venv.pipes, venv.idx_starts[:-1], strict=False):
            pipe.send(("reset", (None if seed is None else seed + start // self.n_agents, None)))
        # Workers send only their non-empty infos as (local index, info) pairs (also from SuperSuit's own
        # reset); expand them to one dict per flat env, as SB3's ``reset_infos`` expects.
        infos = decompress_info(venv.num_envs, venv.idx_starts, venv._receive_info())
        return np.copy(venv.observations_buffers), [dict(info) for info in infos]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async must be called before step_wait"
        obs, rewards, terms, truncs, infos = self.venv.step(self._actions)
        infos = [dict(info) for info in infos]
        rewards = np.asarray(rewards, dtype=np.float32)
        terms = np.asarray(terms, dtype=bool).reshape(self.n_copies, self.n_agents)
        truncs = np.asarray(truncs, dtype=bool).reshape(self.n_copies, self.n_agents)
        self._episode_returns += rewards.reshape(self.n_copies, self.n_agents)
        self._episode_lengths += 1
        # SuperSuit resets a copy when every agent is done, so "done" is a team-level event.
        copy_done = (terms | truncs).all(axis=1)
        dones = np.repeat(copy_done, self.n_agents)
        for copy in np.flatnonzero(copy_done):
            truncated = bool(truncs[copy].any() and not terms[copy].any())
            first = copy * self.n_agents
            for idx in range(first, first + self.n_agents):
                infos[idx]["TimeLimit.truncated"] = truncated
                if "terminal_observation" in infos[idx]:
                    infos[idx]["terminal_observation"] = self._to_channel_first(
                        np.asarray(infos[idx]["terminal_observation"])[None]
                    )[0]
            episode = {
                "r": float(self._episode_returns[copy].mean()),
                "l": int(self._episode_lengths[copy]),
                "t": round(time.time() - self._t_start, 6),
                # Team metrics are the team's, so every agent reports the same: the first agent's stand for the copy.
                **numeric_team_metrics(infos[first]),
            }
            # "episode" is SB3's Monitor key, which an outer VecMonitor overwrites with one agent's own return;
            # "team_episode" is the same record under a key no SB3 wrapper touches, and what this package reads.
            infos[first]["episode"] = infos[first]["team_episode"] = episode
            self._episode_returns[copy] = 0.0
            self._episode_lengths[copy] = 0
        return self._to_channel_first(obs), rewards, dones, infos

    def close(self) -> None:
        self.venv.close()

    def render(self, mode: str | None = None) -> np.ndarray | None:
        return self.venv.render()

    # --- SB3's VecEnv contract on the per-copy envs ------------------------------------------------------
    # Flat index i belongs to copy i // n_agents; the agents of one copy share one PettingZoo ParallelEnv, so
    # these reach that env (once per distinct copy for set_attr and env_method, one result per index).
    def _local_copies(self) -> list[Any] | None:
        """SuperSuit's per-copy envs when they run in this process (``num_cpus`` 0 or 1), else None."""
        return getattr(self.venv, "vec_envs", None)

    def _copy_envs(self, indices: VecEnvIndices) -> tuple[list[int], dict[int, Any]]:
        """The copy of each requested flat index, and each of those copies' PettingZoo ``ParallelEnv``."""
        vec_envs = self._local_copies()
        if vec_envs is None:
            raise NotImplementedError(
                "get_attr, set_attr, env_method and env_is_wrapped reach the per-copy envs only when they run in this "
                "process: build the env with make_vec_env(..., num_cpus=0)."
            )
        copies = [int(index) // self.n_agents for index in self._get_indices(indices)]
        return copies, {copy: vec_envs[copy].par_env for copy in dict.fromkeys(copies)}

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """
        ``attr_name`` of the PettingZoo env behind each flat index (SB3's ``indices``: None, an int or a list),
        from the outermost object of its wrapper chain that has it (as gymnasium's ``get_wrapper_attr``).
        """
        if attr_name == "render_mode" and self._local_copies() is None:
            # SB3's VecEnv.__init__ asks for it; worker-process copies share the render mode the wrapper read.
            return [self.render_mode for _ in self._get_indices(indices)]
        copies, envs = self._copy_envs(indices)
        return [getattr(_holder(envs[copy], attr_name), attr_name) for copy in copies]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on each reached copy's env (where its wrapper chain holds it, else the outermost), once a copy."""
        _, envs = self._copy_envs(indices)
        for env in envs.values():
            setattr(_holder(env, attr_name, default=env), attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call ``method_name`` once on each reached copy's env; each flat index gets its copy's result."""
        copies, envs = self._copy_envs(indices)
        results = {
            copy: getattr(_holder(env, method_name), method_name)(*method_args, **method_kwargs) for copy, env in envs.items()
        }
        return [results[copy] for copy in copies]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Whether the PettingZoo env behind each flat index has ``wrapper_class`` anywhere in its wrapper chain."""
        if issubclass(wrapper_class, gym.Wrapper) and self._local_copies() is None:
            # A gymnasium wrapper (e.g. SB3's Monitor, which VecMonitor asks about) cannot wrap a PettingZoo env, so
            # the answer is known without reaching the worker processes.
            return [False for _ in self._get_indices(indices)]
        copies, envs = self._copy_envs(indices)
        wrapped = {copy: any(isinstance(layer, wrapper_class) for layer in _wrapper_chain(env)) for copy, env in envs.items()}
        return [wrapped[copy] for copy in copies]


def _wrapper_chain(env: Any) -> list[Any]:
    """A PettingZoo/SuperSuit env and every env it wraps (through ``.env`` or ``.aec_env``), outermost first."""
    chain: list[Any] = []
    while env is not None and all(env is not layer for layer in chain):
        chain.append(env)
        env = getattr(env, "env", None) or getattr(env, "aec_env", None)
    return chain


_MISSING = object()


def _holder(env: Any, name: str, default: Any = _MISSING) -> Any:
    """The outermost object of ``env``'s wrapper chain that holds ``name`` itself (not by forwarding it inwards)."""
    for layer in _wrapper_chain(env):
        if name in vars(layer) or hasattr(type(layer), name):
            return layer
    if default is not _MISSING:
        return default
    raise AttributeError(f"Neither {type(env).__name__} nor the envs it wraps have an attribute {name!r}.")
