"""Typed containers shared by the buffers, the algorithms and the evaluation code."""

from typing import NamedTuple

import torch as th


class MultiAgentSequenceSamples(NamedTuple):
    """
    A batch of ``B`` windows of ``T`` contiguous steps, each from one env copy.

    Row layout (Dreamer-style, every step stored once): row ``t`` holds the observation ``o_t``,
    the joint action ``a_{t-1}`` that led to it, the per-agent rewards ``r_t`` received on arriving,
    and the episode flags of ``o_t``. The first row of an episode has ``is_first = 1`` and zero
    action/reward; the terminal observation of an episode is a row of its own with
    ``terminated`` or ``truncated`` set. A transition ``(o_t, a_t, r_t, o_{t+1})`` is therefore
    ``(observations[:, t], actions[:, t + 1], rewards[:, t + 1], observations[:, t + 1])`` and is
    valid where ``is_first[:, t + 1] == 0``, for the agents with ``active[:, t] == 1``.
    """

    observations: th.Tensor  # (B, T, n_agents, *obs_shape), stored dtype (uint8 for images)
    actions: th.Tensor  # (B, T, n_agents) int64 for Discrete, (B, T, n_agents, act_dim) float32 for Box
    rewards: th.Tensor  # (B, T, n_agents) float32
    is_first: th.Tensor  # (B, T) float32
    terminated: th.Tensor  # (B, T) float32
    truncated: th.Tensor  # (B, T) float32
    active: th.Tensor  # (B, T, n_agents) float32: 1 where the agent acts at o_t (0 once it has left the episode)
