"""
The episodes ``probe`` reads: a trained model's own stochastic policy on one in-process copy of its task.

Each episode keeps, besides what the networks are run on, what it takes to rebuild any of its states: the
actions as the env received them and the recurrent state the policy carried after each step, so that
``return_ceiling`` can replay an episode from its seed and branch off it.
"""

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_clwpo.common.env_util import make_vec_env
from sb3_clwpo.common.vec_env import MultiAgentVecEnv
from sb3_clwpo.experiments.probe.state import StateReader
from sb3_clwpo.experiments.runs.config import split_hyperparams

# What ``predict`` carries between steps: CLWPO's ``(h, s, a)`` arrays, one row per flat env, or None (MASAC).
PolicyState = tuple[np.ndarray, ...] | None


class Episode(NamedTuple):
    """One played episode of one env copy; row ``t`` is the observation and the action taken on it."""

    obs: np.ndarray  # (T, n, *obs_shape) as the env returned them
    actions: np.ndarray  # (T, n) discrete or (T, n, A) scaled to [-1, 1] (the replay buffer's actions)
    rewards: np.ndarray  # (T, n) float64, reward after the action of row t
    state: np.ndarray | None  # (T, n, V) the decision variables, None without a state reader
    terminated: bool  # ended by the game (not the time limit)
    env_actions: np.ndarray | None = None  # (T, n[, A]) the actions as the env received them (to replay it)
    policy_states: list[PolicyState] | None = None  # what ``predict`` returned after row t's step


def probe_env(config: Mapping[str, Any], seed: int) -> MultiAgentVecEnv:
    """One in-process copy of the run's task with the run's env settings (``n_envs`` 1, ``num_cpus`` 0)."""
    env_kwargs, _, _ = split_hyperparams(config.get("hyperparams") or {})
    env_kwargs.pop("n_envs", None)
    env_kwargs.pop("num_cpus", None)
    return make_vec_env(config["task"], n_envs=1, seed=seed, **env_kwargs)


def play(model: BaseAlgorithm, env: MultiAgentVecEnv, episodes: int, steps: int, reader: StateReader | None) -> list[Episode]:
    """
    Whole episodes of the model's stochastic policy on one copy, until there are ``episodes`` and ``steps`` steps.

    The first episode starts from ``env``'s next reset (its seed, if one was set), the others follow on.
    """
    obs, state = env.reset(), None
    start = np.ones(env.num_envs, dtype=bool)
    box = isinstance(model.action_space, spaces.Box)
    played: list[Episode] = []
    rows: dict[str, list[Any]] = {key: [] for key in ("obs", "actions", "rewards", "state", "env_actions", "policy_states")}
    total = 0  # steps of the finished episodes
    while len(played) < episodes or total < steps:
        # CLWPO carries its recurrent state; MASAC's predict passes it through as None.
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=False)  # type: ignore[arg-type]
        rows["obs"].append(np.asarray(obs))
        rows["actions"].append(model.policy.scale_action(action) if box else np.asarray(action))
        rows["env_actions"].append(np.array(action))
        rows["policy_states"].append(state)
        if reader is not None:
            rows["state"].append(reader(env))
        obs, reward, dones, infos = env.step(action)
        rows["rewards"].append(np.asarray(reward, dtype=np.float64))
        start = dones
        if dones[0]:
            total += len(rows["rewards"])
            truncated = bool(infos[0].get("TimeLimit.truncated", False))
            stacked = {key: np.stack(value) if value else None for key, value in rows.items() if key != "policy_states"}
            played.append(
                Episode(
                    stacked["obs"],  # type: ignore[arg-type]
                    stacked["actions"],  # type: ignore[arg-type]
                    stacked["rewards"],  # type: ignore[arg-type]
                    stacked["state"],
                    not truncated,
                    stacked["env_actions"],
                    rows["policy_states"],
                )
            )
            rows = {key: [] for key in rows}
    return played


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_{t+1} + gamma G_{t+1}`` backwards over one episode (0 after its end), ``(T, n)``."""
    returns, following = np.zeros_like(rewards), np.zeros(rewards.shape[1:])
    for t in range(len(rewards) - 1, -1, -1):
        following = rewards[t] + gamma * following
        returns[t] = following
    return returns
