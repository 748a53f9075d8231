"""
MASAC policy: per-agent encoders and actors, centralised twin critics per agent (paper Eq. 2-5).

All per-agent modules are agent-batched (``sb3_clwpo.common.layers``): ``n`` agents cost one kernel
call. The critics of agent ``i`` see the joint observation features of all agents and the joint
action. For discrete actions they output one value per own action given the teammates' actions
(``Q_i(o, a^{-i}, .)``), so the expectations over agent ``i``'s own policy in Eq. 2 and Eq. 4 are
exact sums (discrete SAC, Christodoulou 2019); for continuous actions they take the full joint
action and output one value.
"""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_clwpo.common.distributions import ActionSample, CategoricalHead, make_action_head
from sb3_clwpo.common.encoders import make_agent_encoder
from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.precision import autocast


class JointCritic(nn.Module):
    """
    ``n_critics`` centralised critics per agent: ``(joint features, joint actions) -> (B, n, n_q)``.

    Agent ``i``'s input is every agent's features, every teammate's action (its own slot is zero
    for discrete actions and its own action for continuous ones) and a one-hot agent id (which
    distinguishes agents when ``shared=True``).

    :param n_agents: Number of agents
    :param features_dim: Features per agent
    :param action_dim: Width of one encoded action (one-hot size or action dimension)
    :param n_q: Outputs per agent (number of discrete actions, or 1)
    :param net_arch: Hidden layer sizes
    :param n_critics: Number of critics (2: the twin critics of Eq. 2-4)
    :param shared: Share the critic weights between agents
    """

    eye: th.Tensor

    def __init__(
        self,
        n_agents: int,
        features_dim: int,
        action_dim: int,
        n_q: int,
        net_arch: list[int],
        n_critics: int = 2,
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.n_agents, self.action_dim = n_agents, action_dim
        in_features = n_agents * features_dim + n_agents * action_dim + n_agents
        self.q_networks = nn.ModuleList(
            [AgentMLP(n_agents, in_features, net_arch, n_q, shared=shared, layer_norm=True) for _ in range(n_critics)]
        )
        self.register_buffer("eye", th.eye(n_agents), persistent=False)

    def critic_input(self, features: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None) -> th.Tensor:
        """
        :param features: ``(B, n, F)`` features of every agent
        :param actions: ``(B, n, A)`` encoded joint action (teammates' actions for each agent)
        :param own_actions: ``(B, n, A)`` each agent's own action in its own slot, or None (zeros)
        :return: ``(B, n, D)`` one input row per agent
        """
        batch = features.shape[0]
        eye = self.eye.to(actions.dtype)
        per_agent = actions.unsqueeze(1) * (1.0 - eye).unsqueeze(-1)  # (B, i, j, A): teammates j of agent i
        if own_actions is not None:
            per_agent = per_agent + own_actions.unsqueeze(2) * eye.unsqueeze(-1)
        joint = features.reshape(batch, 1, -1).expand(batch, self.n_agents, -1)
        ids = self.eye.to(features.dtype).expand(batch, -1, -1)
        return th.cat([joint, per_agent.reshape(batch, self.n_agents, -1).to(features.dtype), ids], dim=-1)

    def forward(self, features: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None = None) -> list[th.Tensor]:
        x = self.critic_input(features, actions, own_actions)
        return [q(x) for q in self.q_networks]


class MASACPolicy(BasePolicy):
    """
    The MASAC agent: encoders, actors and critics of every agent.

    :param observation_space: One agent's observation space
    :param action_space: One agent's action space (Discrete or 1-D Box)
    :param lr_schedule: Learning rate schedule
    :param n_agents: Number of agents (set by the algorithm from the env)
    :param features_dim: Encoder output size per agent
    :param net_arch: Hidden sizes of actors and critics
    :param share_agent_params: One set of encoder/actor/critic weights for all agents
    :param n_critics: Number of critics per agent
    :param mixed_precision: Run network passes under bf16 autocast
    :param optimizer_class: Optimizer class
    :param optimizer_kwargs: Optimizer keyword arguments
    """

    encoder_type = "CnnPolicy"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_agents: int = 2,
        features_dim: int = 256,
        net_arch: list[int] | None = None,
        share_agent_params: bool = False,
        n_critics: int = 2,
        mixed_precision: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=isinstance(action_space, spaces.Box),
            normalize_images=False,
        )
        self.n_agents, self.features_dim = n_agents, features_dim
        self.net_arch = net_arch if net_arch is not None else [256, 256]
        self.share_agent_params, self.n_critics, self.mixed_precision = share_agent_params, n_critics, mixed_precision
        self.head = make_action_head(action_space)
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        n, shared = self.n_agents, self.share_agent_params
        self.encoder = make_agent_encoder(self.encoder_type, self.observation_space, n, self.features_dim, shared)
        if self.mixed_precision:
            # bf16 convolutions are fastest with channels_last weights on CPU (benchmarks/throughput.py).
            self.encoder.to(memory_format=th.channels_last)  # type: ignore[call-overload]
        self.actor = AgentMLP(n, self.features_dim, self.net_arch, self.head.n_outputs, shared=shared)
        n_q = self.head.n_actions if isinstance(self.head, CategoricalHead) else 1
        self.critic = JointCritic(n, self.features_dim, self.head.action_dim, n_q, self.net_arch, self.n_critics, shared)
        self.critic_target = JointCritic(
            n, self.features_dim, self.head.action_dim, n_q, self.net_arch, self.n_critics, shared
        )
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.actor_optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        # The encoder learns from the critic loss only (the actor sees detached features), as in SAC-AE / DrQ.
        critic_params = [*self.encoder.parameters(), *self.critic.parameters()]
        self.critic_optimizer = self.optimizer_class(critic_params, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_agents=self.n_agents,
            features_dim=self.features_dim,
            net_arch=self.net_arch,
            share_agent_params=self.share_agent_params,
            n_critics=self.n_critics,
            mixed_precision=self.mixed_precision,
        )
        return data

    # --- networks -----------------------------------------------------------------------------
    def autocast(self) -> Any:
        return autocast(self.device, self.mixed_precision)

    def encode(self, obs: th.Tensor) -> th.Tensor:
        """``(..., n, *obs_shape)`` -> ``(..., n, F)`` fp32 features."""
        with self.autocast():
            return self.encoder(obs).float()

    def act(self, features: th.Tensor, deterministic: bool = False) -> ActionSample:
        """Each agent's action from its own features only (decentralised execution)."""
        with self.autocast():
            params = self.actor(features)
        return self.head.sample(params, deterministic)

    def q_values(
        self, features: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None = None, target: bool = False
    ) -> list[th.Tensor]:
        critic = self.critic_target if target else self.critic
        with self.autocast():
            return [q.float() for q in critic(features, actions, own_actions)]

    # --- SB3 interface ------------------------------------------------------------------------
    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        obs = observation
        assert isinstance(obs, th.Tensor)
        if obs.shape[0] % self.n_agents != 0:
            raise ValueError(
                f"predict got {obs.shape[0]} observations; it needs all agents of each env copy "
                f"(a multiple of n_agents={self.n_agents}, flat index copy * n_agents + agent)."
            )
        obs = obs.reshape(-1, self.n_agents, *obs.shape[1:])
        sample = self.act(self.encode(obs), deterministic)
        return sample.action.reshape(-1, *sample.action.shape[2:])

    def set_training_mode(self, mode: bool) -> None:
        self.encoder.train(mode)
        self.actor.train(mode)
        self.critic.train(mode)
        self.training = mode


class CnnPolicy(MASACPolicy):
    """MASAC policy with CNN encoders (pixel frames or small grids)."""

    encoder_type = "CnnPolicy"


class MlpPolicy(MASACPolicy):
    """MASAC policy with MLP encoders (vector observations)."""

    encoder_type = "MlpPolicy"
