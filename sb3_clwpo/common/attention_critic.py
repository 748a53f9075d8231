"""
``TeamAttentionCritic``: centralised twin critics whose cost grows linearly with the team.

``JointCritic`` gives agent ``i``'s critic every agent's features side by side, so each of the ``n`` critics reads
``n`` feature vectors: ``n^2`` first-layer work per row, and a joint vector in which agent ``i``'s own part sits at a
place that moves with ``i``. This critic reads agent ``i``'s own features first, plus a fixed-size summary of its
teammates made by attention over their ``(features, action)`` tokens (MAAC, Iqbal & Sha 2019; MAMBA's
attention over agents): per row, ``n`` token projections and ``n^2`` dot products of width ``attention_dim``, so
the work grows as ``n`` up to a small ``n^2 * attention_dim`` term. The Q head of agent ``i`` then reads
``[f^i, c^i, own action slot, id_i]`` and outputs, as ``JointCritic``, one value per own action (discrete) or
one value of the given own action (continuous), so Eq. 2-4 are unchanged.
"""

import math

import torch as th
from torch import nn

from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.soft_actor_critic import JointCritic


class TeammateAttention(nn.Module):
    """
    Agent ``i``'s summary of its teammates: multi-head attention from ``f^i`` over the tokens ``[f^j, a^j], j != i``.

    :param n_agents: Number of agents
    :param feature_dim: Features per agent
    :param action_dim: Width of one encoded action
    :param attention_dim: Width of the summary (and of the keys, values and queries)
    :param n_heads: Attention heads (``attention_dim`` must be a multiple)
    """

    not_self: th.Tensor

    def __init__(self, n_agents: int, feature_dim: int, action_dim: int, attention_dim: int, n_heads: int) -> None:
        super().__init__()
        if attention_dim % n_heads:
            raise ValueError(f"attention_dim ({attention_dim}) must be a multiple of n_heads ({n_heads}).")
        self.n_heads, self.head_dim = n_heads, attention_dim // n_heads
        self.query = nn.Linear(feature_dim, attention_dim)
        self.key = nn.Linear(feature_dim + action_dim, attention_dim)
        self.value = nn.Sequential(nn.Linear(feature_dim + action_dim, attention_dim), nn.ReLU())
        self.register_buffer("not_self", ~th.eye(n_agents, dtype=th.bool), persistent=False)

    def forward(self, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param features: ``(B, n, F)``
        :param actions: ``(B, n, A)`` every agent's encoded action (agent ``i`` never reads its own token)
        :return: ``(B, n, attention_dim)``; zeros for a team of one
        """
        batch, n = features.shape[:2]
        tokens = th.cat([features, actions.to(features.dtype)], dim=-1)

        def split(x: th.Tensor) -> th.Tensor:  # (B, n, D) -> (B, heads, n, D / heads)
            return x.view(batch, n, self.n_heads, self.head_dim).transpose(1, 2)

        query, key, value = split(self.query(features)), split(self.key(tokens)), split(self.value(tokens))
        if n == 1:
            return th.zeros_like(value.transpose(1, 2).reshape(batch, n, -1))
        scores = query @ key.transpose(-1, -2) / math.sqrt(self.head_dim)  # (B, heads, i, j)
        scores = scores.masked_fill(~self.not_self, float("-inf"))
        weights = th.softmax(scores.float(), dim=-1).to(value.dtype)
        return (weights @ value).transpose(1, 2).reshape(batch, n, -1)


class TeamAttentionCritic(nn.Module):
    """
    ``n_critics`` centralised critics: ``(every agent's features (B, n * F), joint actions (B, n, A))`` ->
    ``n_critics x (B, n, n_q)``, with ``JointCritic``'s interface.

    :param n_agents: Number of agents
    :param feature_dim: Features per agent ``F`` (the joint state is ``n * F`` wide)
    :param action_dim: Width of one encoded action (one-hot size or action dimension)
    :param n_q: Outputs per agent (number of discrete actions, or 1)
    :param net_arch: Hidden layer sizes of the Q heads
    :param n_critics: Number of critics (2: the twin critics of Eq. 2-4)
    :param shared: One Q head for all agents (told apart by the id); the attention is always shared
    :param attention_dim: Width of the teammate summary
    :param n_heads: Attention heads
    """

    eye: th.Tensor

    def __init__(
        self,
        n_agents: int,
        feature_dim: int,
        action_dim: int,
        n_q: int,
        net_arch: list[int],
        n_critics: int = 2,
        shared: bool = False,
        attention_dim: int = 64,
        n_heads: int = 4,
    ) -> None:
        super().__init__()
        self.n_agents, self.feature_dim, self.action_dim = n_agents, feature_dim, action_dim
        self.attention = nn.ModuleList(
            [TeammateAttention(n_agents, feature_dim, action_dim, attention_dim, n_heads) for _ in range(n_critics)]
        )
        in_features = feature_dim + attention_dim + action_dim + n_agents
        self.q_networks = nn.ModuleList(
            [AgentMLP(n_agents, in_features, net_arch, n_q, shared=shared, layer_norm=True) for _ in range(n_critics)]
        )
        self.register_buffer("eye", th.eye(n_agents), persistent=False)

    def forward(self, state: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None = None) -> list[th.Tensor]:
        """
        :param state: ``(B, n * F)`` every agent's features side by side (``JointCritic``'s joint state)
        :param actions: ``(B, n, A)`` encoded joint action; agent ``i`` reads only its teammates' entries
        :param own_actions: ``(B, n, A)`` each agent's own action for its own slot (continuous), or None (zeros)
        :return: one ``(B, n, n_q)`` tensor per critic
        """
        batch = state.shape[0]
        features = state.view(batch, self.n_agents, self.feature_dim)
        own = th.zeros_like(actions) if own_actions is None else own_actions
        ids = self.eye.to(features.dtype).expand(batch, -1, -1)
        outputs = []
        for attention, q_network in zip(self.attention, self.q_networks, strict=True):
            context = attention(features, actions)
            x = th.cat([features, context.to(features.dtype), own.to(features.dtype), ids], dim=-1)
            outputs.append(q_network(x))
        return outputs


CRITIC_TYPES = ("attention", "joint")
DEFAULT_CRITIC_TYPE = "attention"


def make_critic(
    critic_type: str,
    n_agents: int,
    feature_dim: int,
    action_dim: int,
    n_q: int,
    net_arch: list[int],
    n_critics: int = 2,
    shared: bool = False,
) -> "TeamAttentionCritic | JointCritic":
    """
    The centralised critics of MASAC and CLWPO over every agent's ``feature_dim`` features.

    :param critic_type: ``"attention"`` (``TeamAttentionCritic``: own features plus an attention summary of the
        teammates, linear in the team) or ``"joint"`` (``JointCritic``: every agent's features side by side, the
        paper's centralised critic, ``n^2`` in the team)
    """
    if critic_type == "attention":
        return TeamAttentionCritic(n_agents, feature_dim, action_dim, n_q, net_arch, n_critics, shared)
    if critic_type == "joint":
        return JointCritic(n_agents, n_agents * feature_dim, action_dim, n_q, net_arch, n_critics, shared)
    raise ValueError(f"critic_type must be one of {CRITIC_TYPES}, got {critic_type!r}.")
