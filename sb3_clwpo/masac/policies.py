"""
MASAC policy: per-agent encoders and actors, centralised twin critics per agent (paper Eq. 2-5).

All per-agent modules are agent-batched (``sb3_clwpo.common.layers``): ``n`` agents cost one kernel
call. The critics of agent ``i`` (``JointCritic``) see the features of every agent's observation and
the joint action.
"""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule

from sb3_clwpo.common.attention_critic import DEFAULT_CRITIC_TYPE, make_critic
from sb3_clwpo.common.distributions import ActionSample, CategoricalHead, make_action_head
from sb3_clwpo.common.encoders import make_agent_encoder
from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.policies import MultiAgentPolicy


class MASACPolicy(MultiAgentPolicy):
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
    :param critic_type: ``"attention"``: each agent's critic reads its own features and an attention summary of
        its teammates (linear in the team); ``"joint"``: every agent's features side by side (``n^2`` in the team;
        ``common/attention_critic.py``)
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
        critic_type: str = DEFAULT_CRITIC_TYPE,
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
        self.critic_type = critic_type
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
        # The critics read every agent's features (common/attention_critic.py).
        critic_args = (n, self.features_dim, self.head.action_dim, n_q, self.net_arch, self.n_critics, shared)
        self.critic = make_critic(self.critic_type, *critic_args)
        self.critic_target = make_critic(self.critic_type, *critic_args)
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
            critic_type=self.critic_type,
            mixed_precision=self.mixed_precision,
        )
        return data

    # --- networks -----------------------------------------------------------------------------
    def encode(self, obs: th.Tensor) -> th.Tensor:
        """``(..., n, *obs_shape)`` -> ``(..., n, F)`` fp32 features."""
        with self.autocast():
            return self.encoder(obs).float()

    def act(self, features: th.Tensor, deterministic: bool = False) -> ActionSample:
        """Each agent's action from its own features only (decentralised execution)."""
        with self.autocast():
            params = self.actor(features)
        return self.head.sample(params, deterministic)

    # --- SB3 interface ------------------------------------------------------------------------
    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        assert isinstance(observation, th.Tensor)
        obs = self.group_by_copy(observation)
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
