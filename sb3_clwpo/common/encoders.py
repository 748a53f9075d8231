"""
Per-agent observation encoders built from agent-batched layers: ``(B, n, *obs_shape) -> (B, n, features_dim)``.

- ``AgentImageCNN``: pixel frames such as 64x64 grayscale (stride-4/2/1 convolutions, as SB3's NatureCNN);
- ``AgentGridCNN``: small spatial grids such as pursuit's 7x7x3 view (3x3, stride-1 convolutions; a
  stride-4 8x8 kernel would not fit);
- ``AgentMLPEncoder``: flat vectors.

``make_agent_encoder`` picks one from the per-agent observation space and the policy type, and gives
the errors users hit most: images with ``MlpPolicy``, vectors with ``CnnPolicy``.
"""

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_clwpo.common.layers import AgentConv2d, AgentLinear, AgentMLP


def is_pixel_space(space: spaces.Space) -> bool:
    """uint8 frames of at least 36x36 (the smallest NatureCNN input), channel-first: what ``AgentImageCNN`` is built for."""
    return isinstance(space, spaces.Box) and space.dtype == np.uint8 and len(space.shape) == 3 and min(space.shape[1:]) >= 36


# Training batches of at least this many frames per agent run the agents' convolutions one agent at a time, in
# channels_last, rather than as one grouped convolution: on CPU in fp32 the loop took 0.46x the grouped call's time
# forward and backward for 5 agents x 256 frames, 0.73x for 2 agents, while acting batches (a few frames) are faster
# grouped (benchmarks/results/hardware/profiling/update_kernels/avx2.txt). Shared weights take channels_last from the
# same size.
PER_AGENT_CONV_MIN_BATCH = 64
# The same choice under bf16 autocast, where the grouped channels_last call holds out longer: on AVX512-BF16 (no
# AMX) the loop from 256 frames per agent made a whole CLWPO update 0.74-0.87x as long on pistonball_5 and 0.80-0.97x
# on pong (two runs), while at 64 and 128 frames (MASAC's batches) it was no faster than the grouped call
# (benchmarks/results/hardware/profiling/update_kernels/avx512bf16.txt).
PER_AGENT_CONV_MIN_BATCH_BF16 = 256


def _per_agent_convs(batch: int, device: th.device) -> bool:
    if device.type != "cpu":
        return False
    if th.is_autocast_enabled(device.type):
        return batch >= PER_AGENT_CONV_MIN_BATCH_BF16
    return batch >= PER_AGENT_CONV_MIN_BATCH


class AgentEncoder(nn.Module):
    """Base class: maps ``(B, n_agents, *obs_shape)`` to ``(B, n_agents, features_dim)``."""

    features_dim: int

    def __init__(self, observation_space: spaces.Box, n_agents: int, features_dim: int, shared: bool) -> None:
        super().__init__()
        self.obs_shape = tuple(observation_space.shape)
        self.n_agents, self.features_dim, self.shared = n_agents, features_dim, shared
        # Images are stored as uint8 and scaled here, so buffers and env never hold float copies.
        self.scale = 1.0 / 255.0 if observation_space.dtype == np.uint8 else 1.0

    def _head(self, in_features: int) -> nn.Module:
        # LayerNorm + tanh bounds the features, which keeps the critics' inputs well scaled (as in DrQ).
        return nn.Sequential(
            AgentLinear(self.n_agents, in_features, self.features_dim, self.shared), nn.LayerNorm(self.features_dim), nn.Tanh()
        )


class _AgentConvEncoder(AgentEncoder):
    """Shared logic of the convolutional encoders: agents on the channel axis (grouped) or in the batch (shared)."""

    def __init__(
        self,
        observation_space: spaces.Box,
        n_agents: int,
        features_dim: int,
        shared: bool,
        convs: list[tuple[int, int, int, int]],
    ) -> None:
        super().__init__(observation_space, n_agents, features_dim, shared)
        layers: list[nn.Module] = []
        channels = self.obs_shape[0]
        for out_channels, kernel, stride, padding in convs:
            layers += [AgentConv2d(n_agents, channels, out_channels, kernel, stride, padding, shared), nn.ReLU()]
            channels = out_channels
        self.convs = nn.Sequential(*layers)
        with th.no_grad():
            n_flat = self._conv_features(th.zeros(1, n_agents, *self.obs_shape)).shape[-1]
        self.head = self._head(n_flat)

    def _conv_features(self, obs: th.Tensor) -> th.Tensor:
        batch = obs.shape[0]
        channels, height, width = self.obs_shape
        if not self.shared and _per_agent_convs(batch, obs.device):
            return th.stack([self._agent_conv_features(obs[:, agent], agent) for agent in range(self.n_agents)], dim=1)
        if self.shared:
            x = self._scaled(obs.reshape(batch * self.n_agents, channels, height, width))
            if batch >= PER_AGENT_CONV_MIN_BATCH:
                # One convolution for all agents: on training batches channels_last ran it forward and backward in
                # 0.43-0.70x the time of the default layout (64-256 frames per agent, benchmarks/profiling/update_kernels.py).
                x = x.contiguous(memory_format=th.channels_last)
        else:
            x = self._scaled(obs.reshape(batch, self.n_agents * channels, height, width))
        x = self.convs(x)
        # Grouped output channels are agent-major, so this reshape separates agents in both cases.
        return x.reshape(batch, self.n_agents, -1)

    def _agent_conv_features(self, obs: th.Tensor, agent: int) -> th.Tensor:
        """One agent's convolutions on its ``(B, C, H, W)`` frames, flattened: ``(B, n_flat)``."""
        # Scaled first, then into channels_last: the scaling's cast gathers the agent's strided frames into a dense
        # tensor, whose layout change is fast, while a channels_last copy of the strided uint8 slice (2 channels) was
        # the slowest step of the encoder's input (benchmarks/results/hardware/profiling/update_kernels/avx512bf16_frames.txt).
        x = self._scaled(obs).contiguous(memory_format=th.channels_last)
        for module in self.convs:
            x = module.agent_forward(x, agent) if isinstance(module, AgentConv2d) else module(x)
        return x.flatten(1)

    def _scaled(self, obs: th.Tensor) -> th.Tensor:
        # Cast straight to the dtype the convolutions run in (bf16 under autocast) and scaled there, rather than a
        # float32 product that autocast casts again: one pass fewer over the frames, and the same values (uint8 to
        # float is exact, and bf16 arithmetic takes the product in float32 before rounding, as the cast did).
        device_type = obs.device.type
        dtype = th.get_autocast_dtype(device_type) if th.is_autocast_enabled(device_type) else th.float32
        return obs.to(dtype) * self.scale

    def forward(self, obs: th.Tensor) -> th.Tensor:
        lead = obs.shape[:-4]
        x = obs.reshape(-1, self.n_agents, *self.obs_shape)
        return self.head(self._conv_features(x)).reshape(*lead, self.n_agents, self.features_dim)


class AgentImageCNN(_AgentConvEncoder):
    """
    NatureCNN-style encoder per agent for pixel frames (Mnih et al. 2015).

    :param observation_space: One agent's observation space, channel-first ``(C, H, W)``
    :param n_agents: Number of agents
    :param features_dim: Output features per agent
    :param shared: Share the weights between agents
    """

    def __init__(self, observation_space: spaces.Box, n_agents: int, features_dim: int = 256, shared: bool = False) -> None:
        super().__init__(observation_space, n_agents, features_dim, shared, [(32, 8, 4, 0), (64, 4, 2, 0), (64, 3, 1, 0)])


class AgentGridCNN(_AgentConvEncoder):
    """
    Small-kernel CNN per agent for small grids (pursuit's 7x7 view): two padded 3x3 convolutions.

    :param observation_space: One agent's observation space, channel-first ``(C, H, W)``
    :param n_agents: Number of agents
    :param features_dim: Output features per agent
    :param shared: Share the weights between agents
    """

    def __init__(self, observation_space: spaces.Box, n_agents: int, features_dim: int = 256, shared: bool = False) -> None:
        super().__init__(observation_space, n_agents, features_dim, shared, [(32, 3, 1, 1), (64, 3, 1, 1)])


class AgentMLPEncoder(AgentEncoder):
    """
    MLP per agent on the flattened observation.

    :param observation_space: One agent's observation space
    :param n_agents: Number of agents
    :param features_dim: Output features per agent
    :param shared: Share the weights between agents
    :param hidden_sizes: Hidden layer sizes
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        n_agents: int,
        features_dim: int = 256,
        shared: bool = False,
        hidden_sizes: list[int] | None = None,
    ) -> None:
        super().__init__(observation_space, n_agents, features_dim, shared)
        self.n_inputs = int(np.prod(self.obs_shape))
        self.mlp = AgentMLP(n_agents, self.n_inputs, hidden_sizes or [256], features_dim, shared=shared)
        self.norm = nn.Sequential(nn.LayerNorm(features_dim), nn.Tanh())

    def forward(self, obs: th.Tensor) -> th.Tensor:
        lead = obs.shape[: obs.ndim - len(self.obs_shape) - 1]
        x = obs.reshape(*lead, self.n_agents, self.n_inputs).float() * self.scale
        return self.norm(self.mlp(x))


def make_agent_encoder(
    policy_type: str, observation_space: spaces.Space, n_agents: int, features_dim: int, shared: bool = False
) -> AgentEncoder:
    """
    The encoder for ``policy_type`` (``"CnnPolicy"`` or ``"MlpPolicy"``) and one agent's observation space.

    :raises ValueError: images with ``MlpPolicy``, flat vectors with ``CnnPolicy``
    :raises TypeError: observation spaces other than ``Box``
    """
    if not isinstance(observation_space, spaces.Box):
        raise TypeError(f"Unsupported observation space {observation_space}: sb3_clwpo supports Box observations.")
    spatial = len(observation_space.shape) == 3
    if policy_type == "MlpPolicy":
        if is_pixel_space(observation_space):
            raise ValueError(
                f"MlpPolicy got image observations {observation_space.shape}; an MLP on raw pixels does not learn. "
                'Use "CnnPolicy".'
            )
        return AgentMLPEncoder(observation_space, n_agents, features_dim, shared)
    if policy_type == "CnnPolicy":
        if not spatial:
            raise ValueError(f'CnnPolicy needs (C, H, W) observations, got shape {observation_space.shape}. Use "MlpPolicy".')
        if is_pixel_space(observation_space):
            return AgentImageCNN(observation_space, n_agents, features_dim, shared)
        return AgentGridCNN(observation_space, n_agents, features_dim, shared)
    raise ValueError(f'Unknown policy {policy_type!r}: use "CnnPolicy" or "MlpPolicy".')
