"""
``MultiAgentRolloutBuffer``: SB3's ``RolloutBuffer`` over a ``MultiAgentVecEnv``, sampled as joint team steps.

Storage and GAE are SB3's (flat env index ``copy * n_agents + agent``, ``compute_returns_and_advantage``
unchanged); on top of them the buffer keeps what MAPPO needs:

- ``value_preds``: the value network's outputs in its *normalised* scale (for the clipped value loss), beside
  SB3's ``values``, which hold the de-normalised values in reward units that GAE reads;
- ``active``: whether each agent acts from each observation (0 once it has left the episode, see
  ``sb3_clwpo.common.agent_exits``), to mask departed agents out of the losses, as the reference's active masks;
- ``get`` yields minibatches of *joint* steps ``(t, copy)`` with every agent of the copy, because the centralised
  value of each agent reads the observations of all agents of its copy.
"""

from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.vec_env import VecNormalize


class MultiAgentRolloutSamples(NamedTuple):
    """A minibatch of ``B`` joint steps, each with all ``n`` agents of one env copy."""

    observations: th.Tensor  # (B, n, *obs_shape), stored dtype (uint8 for images)
    actions: th.Tensor  # (B, n) int64 for Discrete, (B, n, act_dim) float32 for Box (unclipped samples)
    old_values: th.Tensor  # (B, n) value network outputs at collection time, normalised scale
    old_log_prob: th.Tensor  # (B, n)
    advantages: th.Tensor  # (B, n) GAE advantages, reward units (not yet standardised)
    returns: th.Tensor  # (B, n) lambda-returns, reward units
    active: th.Tensor  # (B, n) float32: 1 where the agent acts from the observation


class MultiAgentRolloutBuffer(RolloutBuffer):
    """
    Rollout buffer of ``buffer_size`` steps of ``n_envs = n_copies * n_agents`` flat envs (see the module docstring).

    :param buffer_size: Steps per flat env (``n_steps`` of the algorithm)
    :param observation_space: One agent's observation space
    :param action_space: One agent's action space (``Discrete`` or ``Box``)
    :param device: PyTorch device of the samples
    :param gae_lambda: GAE's lambda
    :param gamma: Discount factor
    :param n_envs: Number of flat envs, ``n_copies * n_agents``
    :param n_agents: Number of agents per env copy
    """

    value_preds: np.ndarray
    active: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1.0,
        gamma: float = 0.99,
        n_envs: int = 1,
        *,
        n_agents: int,
    ) -> None:
        if n_agents < 1 or n_envs % n_agents != 0:
            raise ValueError(
                f"n_envs={n_envs} is not a multiple of n_agents={n_agents}: the flat env index must be copy * n_agents + agent"
            )
        self.n_agents = n_agents
        self.n_copies = n_envs // n_agents
        super().__init__(buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        super().reset()
        self.value_preds = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.active = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        episode_start: np.ndarray,
        value: th.Tensor,
        log_prob: th.Tensor,
        *,
        value_pred: th.Tensor,
        active: np.ndarray,
    ) -> None:
        """
        SB3's ``add`` (``value`` in reward units), plus:

        :param value_pred: The value network's outputs (normalised scale), one per flat env
        :param active: Per flat env, whether the agent acts from ``obs``
        """
        pos = self.pos
        self.value_preds[pos] = value_pred.detach().cpu().numpy().reshape(self.n_envs)
        self.active[pos] = np.asarray(active, dtype=np.float32).reshape(self.n_envs)
        super().add(obs, action, reward, episode_start, value, log_prob)

    def _team(self, array: np.ndarray) -> np.ndarray:
        """``(T, n_envs, ...)`` -> ``(T * n_copies, n_agents, ...)``: one row per joint step."""
        return array.reshape(self.buffer_size * self.n_copies, self.n_agents, *array.shape[2:])

    def get(self, batch_size: int | None = None) -> Generator[MultiAgentRolloutSamples, None, None]:  # type: ignore[override]
        """
        Minibatches of ``batch_size`` joint steps in a random order, covering the whole rollout once.

        :param batch_size: Joint steps per minibatch (None: the whole rollout in one minibatch)
        """
        assert self.full, "The rollout buffer is not full: collect n_steps steps first."
        n_joint = self.buffer_size * self.n_copies
        batch_size = n_joint if batch_size is None else batch_size
        indices = np.random.permutation(n_joint)
        for start in range(0, n_joint, batch_size):
            yield self._get_samples(indices[start : start + batch_size])

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> MultiAgentRolloutSamples:
        actions = self._team(self.actions)[batch_inds]
        if isinstance(self.action_space, spaces.Discrete):
            actions_tensor = th.as_tensor(actions[..., 0].astype(np.int64), device=self.device)
        else:
            actions_tensor = self.to_torch(actions.astype(np.float32))
        return MultiAgentRolloutSamples(
            observations=th.as_tensor(self._team(self.observations)[batch_inds], device=self.device),
            actions=actions_tensor,
            old_values=self.to_torch(self._team(self.value_preds)[batch_inds]),
            old_log_prob=self.to_torch(self._team(self.log_probs)[batch_inds]),
            advantages=self.to_torch(self._team(self.advantages)[batch_inds]),
            returns=self.to_torch(self._team(self.returns)[batch_inds]),
            active=self.to_torch(self._team(self.active)[batch_inds]),
        )
