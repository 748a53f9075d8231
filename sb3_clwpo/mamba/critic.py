"""
MAMBA's attention critic (Egorov & Shpilman 2022, Sec. 4.2; the reference's ``networks/dreamer/critic.py``).

Each agent's features ``f^i = [h^i, z^i]`` are embedded (``ReLU(W f^i)``), one self-attention layer mixes the
agents' embeddings, and a one-hidden-layer MLP reads agent ``i``'s mixed embedding: ``V^i(f^1..f^n)``. The
value of agent ``i`` therefore reads every agent's features (centralised training), while the actors read their
own features only.
"""

import torch as th
from torch import nn

from sb3_clwpo.common.layers import AgentLinear, AgentMLP
from sb3_clwpo.mamba.attention import AgentAttention


class AttentionCritic(nn.Module):
    """
    ``(..., n, feature_dim) -> (..., n)`` state values, each reading all agents through attention.

    :param n_agents: Number of agents
    :param feature_dim: Width of one agent's features
    :param hidden_dim: Width of the embeddings, the attention and the value MLP (``HIDDEN``, 256, in the reference)
    :param n_heads: Attention heads
    :param shared: Share the per-agent embedding and value MLP between agents
    """

    def __init__(self, n_agents: int, feature_dim: int, hidden_dim: int = 256, n_heads: int = 8, shared: bool = False) -> None:
        super().__init__()
        self.embed = nn.Sequential(AgentLinear(n_agents, feature_dim, hidden_dim, shared), nn.ReLU())
        self.attention = AgentAttention(n_agents, hidden_dim, n_layers=1, n_heads=n_heads)
        self.value = nn.Sequential(nn.ReLU(), AgentMLP(n_agents, hidden_dim, [hidden_dim], 1, shared=shared))

    def forward(self, features: th.Tensor) -> th.Tensor:
        return self.value(self.attention(self.embed(features))).squeeze(-1)
