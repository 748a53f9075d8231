"""
Self-attention across agents: MAMBA's communication block (Egorov & Shpilman 2022, Sec. 4.1-4.2).

A stack of transformer encoder layers (Vaswani et al. 2017) over the agent axis of ``(..., n_agents, dim)``:
every agent's vector attends over all agents' vectors of the same env copy. A sinusoidal encoding of the agent
index is added first (as the reference's ``AttentionEncoder``, with 8 heads and a feed-forward width equal to the
model width: seen in a fork of ``jbr-ai-labs/mamba``, corail-research/Imitation-Guided_World_Models, whose
``networks/transformer/layers.py`` the stored copy of the reference lacks), so agent ``i`` knows which of the
messages is its own.

MAMBA uses it twice: in the world model's transition, over the agents' embeddings of ``(z^i_{t-1}, a^i_{t-1})``
before each agent's GRU (three layers, dropout 0.1 in the reference ``jbr-ai-labs/mamba``), and in the critic,
over the agents' embedded features (one layer).
"""

import math

import torch as th
from torch import nn


def agent_position_encoding(n_agents: int, dim: int) -> th.Tensor:
    """The sinusoidal position table of Vaswani et al. (2017, Sec. 3.5) for positions ``0..n_agents - 1``: ``(n, dim)``."""
    position = th.arange(n_agents, dtype=th.float32).unsqueeze(-1)
    frequency = th.exp(-math.log(10000.0) * (th.arange(dim) // 2 * 2).float() / dim)
    angle = position * frequency
    return th.where(th.arange(dim) % 2 == 0, th.sin(angle), th.cos(angle))


class AgentAttention(nn.Module):
    """
    ``n_layers`` transformer encoder layers over the agent axis: ``(..., n_agents, dim) -> (..., n_agents, dim)``.

    :param n_agents: Number of agents (the length of the position table)
    :param dim: Width of each agent's vector (the model width of the layers)
    :param n_layers: Number of encoder layers
    :param n_heads: Attention heads per layer (must divide ``dim``)
    :param dropout: Dropout of the attention and feed-forward blocks (training mode only)
    """

    positions: th.Tensor

    def __init__(self, n_agents: int, dim: int, n_layers: int = 1, n_heads: int = 8, dropout: float = 0.0) -> None:
        super().__init__()
        if n_layers < 1:
            raise ValueError(f"n_layers must be >= 1, got {n_layers}.")
        if n_heads < 1 or dim % n_heads != 0:
            raise ValueError(f"attention_heads={n_heads} must divide the attention width {dim} (e.g. attention_heads=1).")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"attention dropout must be in [0, 1), got {dropout}.")
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(dim, n_heads, dim_feedforward=dim, dropout=dropout, batch_first=True)
            for _ in range(n_layers)
        )
        self.register_buffer("positions", agent_position_encoding(n_agents, dim), persistent=False)

    def forward(self, x: th.Tensor) -> th.Tensor:
        lead = x.shape[:-2]
        # The encoder layers take (batch, sequence, dim): every leading axis is batch, the agents are the sequence.
        out = (x + self.positions.to(x.dtype)).reshape(-1, *x.shape[-2:])
        for layer in self.layers:
            out = layer(out)
        return out.reshape(*lead, *out.shape[-2:])
