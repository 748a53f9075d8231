"""Helpers of the env tests: fixed-action rollouts, raw SuperSuit envs and a toy ParallelEnv."""

import warnings
from typing import Any

import numpy as np
import supersuit as ss
from gymnasium import spaces
from pettingzoo.butterfly import pistonball_v6
from pettingzoo.utils.env import ParallelEnv

from sb3_clwpo.common.vec_env import MultiAgentVecEnv

STAY = 1  # discrete pistonball: 0 = down, 1 = stay, 2 = up (pettingzoo docs; the env applies ``action - 1``)
POSSIBLE_AGENTS = {
    "pistonball_5": [f"piston_{i}" for i in range(5)],
    "cooperative_pong": ["paddle_0", "paddle_1"],
    "pursuit": [f"pursuer_{i}" for i in range(6)],
}


# Pursuit where one pursuer on an evader catches it (surround=False, n_catch=1) on a small map: random moves catch
# evaders within a few steps, so a count of caught evaders stuck at 0 cannot pass the tests.
CATCHY_PURSUIT: dict[str, Any] = {"x_size": 8, "y_size": 8, "surround": False, "n_catch": 1, "n_evaders": 10}


def raw_supersuit(n_envs: int = 1, num_cpus: int = 0, base_class: str = "stable_baselines3", max_cycles: int = 10) -> Any:
    """SuperSuit's own pipeline for pistonball_5 with the same preprocessing as ``make_vec_env``."""
    env = pistonball_v6.parallel_env(n_pistons=5, max_cycles=max_cycles, continuous=False)
    env = ss.dtype_v0(ss.resize_v1(ss.color_reduction_v0(env, "full"), 16, 16), np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), n_envs, num_cpus=num_cpus, base_class=base_class)


def fixed_actions(env: MultiAgentVecEnv, n_steps: int, seed: int = 0) -> np.ndarray:
    """The same action sequence for every env built alike: shape ``(n_steps, num_envs, *action_shape)``."""
    space = env.action_space
    if isinstance(space, spaces.Discrete):
        return np.random.default_rng(seed).integers(0, space.n, size=(n_steps, env.num_envs))
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, size=(n_steps, env.num_envs, *space.shape)).astype(space.dtype)


def rollout(env: MultiAgentVecEnv, actions: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]]:
    return [env.step(action) for action in actions]


def assert_same_trajectory(first: list, second: list) -> None:
    for (obs_a, rew_a, done_a, _), (obs_b, rew_b, done_b, _) in zip(first, second, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(done_a, done_b)


def trajectories_differ(first: list, second: list) -> bool:
    return any(not np.array_equal(a[0], b[0]) or not np.array_equal(a[1], b[1]) for a, b in zip(first, second, strict=True))


class ToyParallelEnv(ParallelEnv):
    """
    A tiny parallel env. Agent ``i`` observes a Box of ``obs_shapes[i]`` and acts in ``Discrete(action_sizes[i])``;
    every agent is truncated after ``episode_len`` steps, and agent 0 alone reports ``terminated`` from step
    ``agent_0_ends_at`` on (it stays in ``agents``, as SuperSuit's ``MarkovVectorEnv`` requires).
    """

    metadata: dict[str, Any] = {"name": "toy_v0"}
    render_mode = None

    def __init__(
        self,
        obs_shapes: tuple[tuple[int, ...], ...] = ((2,), (2,)),
        action_sizes: tuple[int, ...] = (2, 2),
        episode_len: int = 4,
        agent_0_ends_at: int | None = None,
    ) -> None:
        self.possible_agents = [f"agent_{i}" for i in range(len(obs_shapes))]
        self.agents = list(self.possible_agents)
        self._obs_spaces = {
            a: spaces.Box(0.0, 1.0, shape, np.float32) for a, shape in zip(self.possible_agents, obs_shapes, strict=True)
        }
        self._act_spaces = {a: spaces.Discrete(n) for a, n in zip(self.possible_agents, action_sizes, strict=True)}
        self.episode_len = episode_len
        self.agent_0_ends_at = agent_0_ends_at
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: np.full(self._obs_spaces[a].shape, self.t / self.episode_len, np.float32) for a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.agents = list(self.possible_agents)
        self.t = 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        self.t += 1
        first = self.possible_agents[0]
        ended = self.agent_0_ends_at is not None and self.t >= self.agent_0_ends_at
        terms = {a: a == first and ended for a in self.agents}
        truncs = dict.fromkeys(self.agents, self.t >= self.episode_len)
        return self._obs(), dict.fromkeys(self.agents, 1.0), terms, truncs, {a: {} for a in self.agents}
