"""Tiny env and model configurations shared by the tests: small images, short episodes, small networks."""

import copy
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

from sb3_clwpo import make_vec_env
from sb3_clwpo.common.vec_env import MultiAgentVecEnv

TINY_POLICY = {"features_dim": 16, "net_arch": [32]}
TINY_MASAC: dict[str, Any] = {
    "learning_starts": 40,
    "batch_size": 8,
    "buffer_size": 600,
    "policy_kwargs": TINY_POLICY,
}


def tiny_env(task: str = "pistonball_5", n_envs: int = 2, seed: int = 0, **kwargs: Any) -> MultiAgentVecEnv:
    if task.startswith("pistonball"):
        kwargs.setdefault("max_cycles", 15)
    if task != "pursuit":
        kwargs.setdefault("image_size", 36)
    return make_vec_env(task, n_envs=n_envs, seed=seed, **kwargs)


class VectorTeamEnv(ParallelEnv):
    """Two agents with 4-d vector observations; reward 1 when both pick the action matching obs[0] > 0."""

    metadata = {"name": "vector_team_v0", "render_modes": []}

    def __init__(self, max_cycles: int = 10) -> None:
        self.possible_agents = ["a_0", "a_1"]
        self.max_cycles = max_cycles
        self._rng = np.random.default_rng()
        self.render_mode = None

    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (4,), np.float32)

    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(2)

    def _obs(self) -> dict[str, np.ndarray]:
        self._state = self._rng.uniform(-1, 1, 4).astype(np.float32)
        return {agent: self._state.copy() for agent in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents, self._t = list(self.possible_agents), 0
        return self._obs(), {agent: {} for agent in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        self._t += 1
        target = int(self._state[0] > 0)
        reward = float(all(int(a) == target for a in actions.values()))
        truncated = self._t >= self.max_cycles
        obs = self._obs()
        rewards = dict.fromkeys(self.agents, reward)
        terms = dict.fromkeys(self.agents, False)
        truncs = dict.fromkeys(self.agents, truncated)
        infos: dict[str, dict] = {agent: {} for agent in self.agents}
        if truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos


@pytest.fixture
def env() -> MultiAgentVecEnv:
    return tiny_env()


# One intra-op thread: the tests are tiny, and two processes each spinning two OpenMP threads on a
# 2-core machine slow each other down by an order of magnitude.
th.set_num_threads(1)

TINY_CLWPO: dict[str, Any] = {
    "learning_starts": 60,
    "batch_size": 4,
    "seq_len": 6,
    "buffer_size": 800,
    "train_freq": 2,
    "policy_kwargs": {"embed_dim": 16, "hidden_dim": 16, "local_dim": 8, "global_dim": 8, "mlp_dim": 32, "net_arch": [32]},
}

TINY_MAPPO: dict[str, Any] = {
    "n_steps": 16, "batch_size": 16, "n_epochs": 2, "policy_kwargs": {"features_dim": 16, "net_arch": [32]},
}  # fmt: skip

TINY_MAMBA_POLICY: dict[str, Any] = {
    "embed_dim": 16, "hidden_dim": 16, "n_categoricals": 4, "n_classes": 4, "attention_dim": 16,
    "attention_layers": 1, "attention_heads": 2, "mlp_dim": 32, "net_arch": [32], "critic_dim": 16,
}  # fmt: skip
TINY_MAMBA: dict[str, Any] = {
    "learning_starts": 60, "batch_size": 4, "seq_len": 6, "buffer_size": 800, "train_freq": 2, "gradient_steps": 1,
    "world_model_gradient_steps": 2, "horizon": 3, "ppo_epochs": 2, "ppo_batch_size": 32, "policy_kwargs": TINY_MAMBA_POLICY,
}  # fmt: skip


@pytest.fixture
def make() -> Iterator[Callable[..., MultiAgentVecEnv]]:
    """``make_vec_env`` with small images by default; closes every env (and its worker processes) afterwards."""
    built: list[MultiAgentVecEnv] = []

    def _make(task: Any = "pistonball_5", **kwargs: Any) -> MultiAgentVecEnv:
        kwargs.setdefault("image_size", 16)
        env = make_vec_env(task, **kwargs)
        built.append(env)
        return env

    yield _make
    for env in built:
        env.close()


# The experiments CLI's hyperparameters (env, eval and algorithm settings, as `--hyperparams` would give them) of
# a tiny run of each algorithm: 15-step pistonball episodes in one copy, 36x36 images, tiny networks.
TINY_ENV_AND_EVAL: dict[str, Any] = {"n_envs": 1, "image_size": 36, "max_cycles": 15, "eval_freq": 10, "n_eval_episodes": 1}
TINY_TRAIN: dict[str, dict[str, Any]] = {
    "masac": {**TINY_ENV_AND_EVAL, **TINY_MASAC, "learning_starts": 40, "batch_size": 4},
    "clwpo": {**TINY_ENV_AND_EVAL, **TINY_CLWPO, "learning_starts": 40},
    "mappo": {**TINY_ENV_AND_EVAL, **TINY_MAPPO},
    "mamba": {**TINY_ENV_AND_EVAL, **TINY_MAMBA, "learning_starts": 40},
    "ppo": {
        **TINY_ENV_AND_EVAL,
        "n_steps": 16,
        "batch_size": 16,
        "n_epochs": 1,
        "policy_kwargs": {"features_extractor_kwargs": {"features_dim": 16}, "net_arch": [32]},
    },
}


@pytest.fixture
def tiny_kwargs() -> Callable[[type], dict[str, Any]]:
    """A fresh copy of an algorithm's tiny configuration (``TINY_MASAC``, ``TINY_CLWPO``) that a test may change."""
    from sb3_clwpo import CLWPO, MASAC

    configs = {MASAC: TINY_MASAC, CLWPO: TINY_CLWPO}
    return lambda model_class: copy.deepcopy(configs[model_class])
