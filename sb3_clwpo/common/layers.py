"""
Agent-batched layers: ``n`` agents' independent weights applied in one kernel call.

Every per-agent network of the package (encoders, actors, critics, teammate models) is built from
these, so that adding agents makes the batch wider instead of adding Python-level loops. With
``shared=True`` the agents use one set of weights (parameter sharing) and the same call folds the
agent axis into the batch.
"""

import math
from typing import Any

import torch as th
from torch import nn


def _init_agent_weights(weight: th.Tensor, bias: th.Tensor) -> None:
    """nn.Linear's initialisation of each agent's slice of an agent-major ``(n_weights, in, out)`` weight."""
    with th.no_grad():
        bound = 1.0 / math.sqrt(weight.shape[1])
        for idx in range(weight.shape[0]):
            nn.init.kaiming_uniform_(weight[idx].T, a=math.sqrt(5))
        nn.init.uniform_(bias, -bound, bound)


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
        _init_agent_weights(self.weight, self.bias)

    def forward(self, x: th.Tensor) -> th.Tensor:
        if x.shape[-2] != self.n_agents:
            raise ValueError(f"AgentLinear expects (..., {self.n_agents}, {self.in_features}), got {tuple(x.shape)}.")
        if self.shared:
            return x @ self.weight[0] + self.bias[0]
        return th.einsum("...ni,nio->...no", x, self.weight) + self.bias

    def extra_repr(self) -> str:
        return f"n_agents={self.n_agents}, in={self.in_features}, out={self.out_features}, shared={self.shared}"


class SharedInputAgentLinear(nn.Module):
    """
    ``AgentLinear`` on rows ``[x, y_i]`` whose first part ``x`` every agent shares:
    ``(x (..., shared_in), y (..., n_agents, agent_in)) -> (..., n_agents, out)``.

    The shared part is one ``(shared_in, n_agents * out)`` product rather than ``n_agents`` products of a copy of ``x``
    each, so the weight is stored input-major, ``(shared_in + agent_in, n_weights, out)``. Centralised critics read
    every agent's features this way (``JointCritic``): over 20 agents' features their forward and backward pass took
    0.66x the time of ``AgentLinear`` on the concatenated rows (``benchmarks/update_kernels.py --sections
    joint_critic``). The same seed draws the same weights as ``AgentLinear``, and its saved agent-major weights load.

    :param n_agents: Number of agents (the second-to-last axis of ``y``)
    :param shared_in: Size of the shared input ``x``
    :param agent_in: Size of each agent's own input ``y_i``
    :param out_features: Output size per agent
    :param shared: One weight for all agents instead of one per agent
    """

    def __init__(self, n_agents: int, shared_in: int, agent_in: int, out_features: int, shared: bool = False) -> None:
        super().__init__()
        self.n_agents, self.shared_in, self.agent_in, self.out_features = n_agents, shared_in, agent_in, out_features
        self.shared = shared
        n_weights = 1 if shared else n_agents
        self.weight = nn.Parameter(th.empty(shared_in + agent_in, n_weights, out_features))
        self.bias = nn.Parameter(th.empty(n_weights, out_features))
        self.reset_parameters()
        self.register_load_state_dict_pre_hook(_input_major_weight)

    def reset_parameters(self) -> None:
        # Drawn in AgentLinear's agent-major layout, so that a seed gives the same network either way.
        agent_major = th.empty(self.weight.shape[1], self.weight.shape[0], self.out_features)
        _init_agent_weights(agent_major, self.bias)
        with th.no_grad():
            self.weight.copy_(agent_major.transpose(0, 1))

    def forward(self, x: th.Tensor, y: th.Tensor) -> th.Tensor:
        if y.shape[-2:] != (self.n_agents, self.agent_in) or x.shape[-1] != self.shared_in:
            raise ValueError(
                f"SharedInputAgentLinear expects x (..., {self.shared_in}) and y (..., {self.n_agents}, {self.agent_in}), "
                f"got {tuple(x.shape)} and {tuple(y.shape)}."
            )
        n_weights = self.weight.shape[1]
        shared_part = x @ self.weight[: self.shared_in].reshape(self.shared_in, n_weights * self.out_features)
        agent_weight = self.weight[self.shared_in :]
        own = y @ agent_weight[:, 0] if self.shared else th.einsum("...ni,ino->...no", y, agent_weight)
        return shared_part.unflatten(-1, (n_weights, self.out_features)) + own + self.bias

    def extra_repr(self) -> str:
        return (
            f"n_agents={self.n_agents}, shared_in={self.shared_in}, agent_in={self.agent_in}, out={self.out_features}, "
            f"shared={self.shared}"
        )


def _input_major_weight(module: SharedInputAgentLinear, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
    """Load an agent-major ``(n_weights, in, out)`` weight (``AgentLinear``'s, saved before this layer existed)."""
    saved = state_dict.get(f"{prefix}weight")
    if saved is not None and saved.shape == module.weight.transpose(0, 1).shape != module.weight.shape:
        state_dict[f"{prefix}weight"] = saved.transpose(0, 1).contiguous()


def input_major_moments(optimizer: th.optim.Optimizer, state_dict: dict[str, Any]) -> None:
    """
    Optimizer-side ``_input_major_weight``: moments saved for an agent-major weight are transposed to the parameter's
    input-major layout (register with ``optimizer.register_load_state_dict_pre_hook``).
    """
    params = [param for group in optimizer.param_groups for param in group["params"]]
    saved_ids = [idx for group in state_dict["param_groups"] for idx in group["params"]]
    for param, idx in zip(params, saved_ids, strict=False):
        for key, value in state_dict["state"].get(idx, {}).items():
            is_tensor = isinstance(value, th.Tensor) and value.dim() == 3 == param.dim()
            if is_tensor and value.shape != param.shape and value.transpose(0, 1).shape == param.shape:
                state_dict["state"][idx][key] = value.transpose(0, 1).contiguous()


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
        loop of these runs faster than one grouped call on CPU (``_AgentConvEncoder``, ``benchmarks/update_kernels.py``).
        """
        rows = slice(agent * self.agent_out_channels, (agent + 1) * self.agent_out_channels)
        weight = self.weight[rows].contiguous(memory_format=th.channels_last)
        bias = None if self.bias is None else self.bias[rows]
        x = x.contiguous(memory_format=th.channels_last)
        return nn.functional.conv2d(x, weight, bias, self.stride, self.padding, self.dilation)
