"""
Agent-batched layers: ``n`` agents' independent weights applied in one kernel call.

Every per-agent network of the package (encoders, actors, critics, teammate models) is built from
these, so that adding agents makes the batch wider instead of adding Python-level loops. With
``shared=True`` the agents use one set of weights (parameter sharing) and the same call folds the
agent axis into the batch.
"""

import math

import torch as th
from torch import nn


class AgentLinear(nn.Module):
    """
    ``n_agents`` independent affine maps: ``(..., n_agents, in) -> (..., n_agents, out)``.

    :param n_agents: Number of agents (the second-to-last input axis)
    :param in_features: Input size per agent
    :param out_features: Output size per agent
    :param shared: One weight for all agents instead of one per agent
    """

    def __init__(self, n_agents: int, in_features: int, out_features: int, shared: bool = False) -> None:
        super().__init__()
        self.n_agents, self.in_features, self.out_features, self.shared = n_agents, in_features, out_features, shared
        n_weights = 1 if shared else n_agents
        self.weight = nn.Parameter(th.empty(n_weights, in_features, out_features))
        self.bias = nn.Parameter(th.empty(n_weights, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Same scheme as nn.Linear, applied to each agent's slice.
        bound = 1.0 / math.sqrt(self.in_features)
        for idx in range(self.weight.shape[0]):
            nn.init.kaiming_uniform_(self.weight[idx].T, a=math.sqrt(5))
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        if x.shape[-2] != self.n_agents:
            raise ValueError(f"AgentLinear expects (..., {self.n_agents}, {self.in_features}), got {tuple(x.shape)}.")
        if self.shared:
            return x @ self.weight[0] + self.bias[0]
        return th.einsum("...ni,nio->...no", x, self.weight) + self.bias

    def extra_repr(self) -> str:
        return f"n_agents={self.n_agents}, in={self.in_features}, out={self.out_features}, shared={self.shared}"


class AgentMLP(nn.Sequential):
    """
    An MLP per agent from ``AgentLinear`` layers: ``(..., n_agents, in) -> (..., n_agents, out)``.

    :param n_agents: Number of agents
    :param in_features: Input size per agent
    :param hidden_sizes: Hidden layer sizes
    :param out_features: Output size per agent
    :param activation: Activation class between layers
    :param shared: Share the weights between agents
    :param layer_norm: LayerNorm after each hidden layer (stabilises critics and world models)
    """

    def __init__(
        self,
        n_agents: int,
        in_features: int,
        hidden_sizes: list[int],
        out_features: int,
        activation: type[nn.Module] = nn.ReLU,
        shared: bool = False,
        layer_norm: bool = False,
    ) -> None:
        layers: list[nn.Module] = []
        last = in_features
        for size in hidden_sizes:
            layers.append(AgentLinear(n_agents, last, size, shared))
            if layer_norm:
                layers.append(nn.LayerNorm(size))
            layers.append(activation())
            last = size
        layers.append(AgentLinear(n_agents, last, out_features, shared))
        super().__init__(*layers)


class AgentConv2d(nn.Conv2d):
    """
    ``n_agents`` independent convolutions as one grouped convolution.

    Input ``(B, n_agents * in_channels, H, W)`` (agents stacked on the channel axis), output
    ``(B, n_agents * out_channels, H', W')``. With ``shared=True`` the caller folds agents into the
    batch instead and this is a plain convolution.

    :param n_agents: Number of agents
    :param in_channels: Input channels per agent
    :param out_channels: Output channels per agent
    :param kernel_size: Kernel size
    :param stride: Stride
    :param padding: Padding
    :param shared: Share the weights between agents
    """

    def __init__(
        self,
        n_agents: int,
        in_channels: int,
        out_channels: int,
        kernel_size: int,
        stride: int = 1,
        padding: int = 0,
        shared: bool = False,
    ) -> None:
        groups = 1 if shared else n_agents
        super().__init__(in_channels * groups, out_channels * groups, kernel_size, stride, padding, groups=groups)
        self.agent_out_channels = out_channels

    def agent_forward(self, x: th.Tensor, agent: int) -> th.Tensor:
        """
        Agent ``agent``'s convolution alone, on its own ``(B, in_channels, H, W)`` input, in ``channels_last``.

        The same weights as the grouped call (its ``agent``-th block of output channels). On large training batches a
        loop of these runs faster than one grouped call on CPU (``_AgentConvEncoder``,
        ``benchmarks/profiling/update_kernels.py``).
        """
        rows = slice(agent * self.agent_out_channels, (agent + 1) * self.agent_out_channels)
        weight = self.weight[rows].contiguous(memory_format=th.channels_last)
        bias = None if self.bias is None else self.bias[rows]
        x = x.contiguous(memory_format=th.channels_last)
        return nn.functional.conv2d(x, weight, bias, self.stride, self.padding, self.dilation)
