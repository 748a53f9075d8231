"""
MAPPO policy: a parameter-shared actor on each agent's own observation and a centralised value per agent.

Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games" (Sec. 3 and 5):

- actor ``pi(a^i | o^i, id_i)``: one network for all agents (parameter sharing), fed the agent's own observation
  and a one-hot agent id, so that execution is decentralised: agent ``i``'s action never reads another agent's
  observation;
- value ``V(o^1, ..., o^n, id_i)``: one network for all agents, fed the features of *every* agent of the same
  env copy (concatenated in agent order) and agent ``i``'s one-hot id, giving one value per agent: the paper's "CL"
  value input (the concatenation of the local observations; pixel envs provide no global state for its "EP"/"AS"
  inputs), made agent-specific by the id (Sec. 5.2);
- ``share_features_extractor`` (SB3 PPO's name) decides whether actor and value read one encoder. ``CnnPolicy``
  shares it by default, as SB3 PPO's ``CnnPolicy``: each frame is encoded once per pass and the encoder learns from
  both losses (the value loss through ``vf_coef``), stepped and clipped with the actor. On pistonball_5 that
  learned faster than the reference's separate networks at a third of the time (``docs/experiments.md``,
  "MAPPO's pixel settings"), and the convolutions are most of a pixel update's cost. ``MlpPolicy`` keeps the
  reference's separate actor and value networks with separate optimizers, so that the policy loss never moves the
  value's weights and the value loss never moves the actor's.

All per-agent modules are the package's agent-batched layers; ``share_agent_params=False`` gives each agent its
own weights in the same single kernel call.
"""

import math
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.distributions import Categorical, Distribution, Normal

from sb3_clwpo.common.encoders import make_agent_encoder
from sb3_clwpo.common.layers import AgentLinear, AgentMLP
from sb3_clwpo.common.policies import MultiAgentPolicy
from sb3_clwpo.mappo.value_norm import ValueNorm


def _orthogonal_init(module: nn.Module, gain: float) -> None:
    """Orthogonal weights (each agent's slice of an ``AgentLinear`` on its own) and zero biases, as PPO's reference codes."""
    with th.no_grad():
        if isinstance(module, AgentLinear):
            for idx in range(module.weight.shape[0]):
                weight = th.empty(module.out_features, module.in_features)
                nn.init.orthogonal_(weight, gain=gain)
                module.weight[idx].copy_(weight.T)
            module.bias.zero_()
        elif isinstance(module, nn.Conv2d | nn.Linear):
            # Drawn into a contiguous tensor and copied: ``orthogonal_`` views its argument as a matrix, which a
            # channels_last weight (the encoders under mixed precision) cannot be.
            weight = th.empty_like(module.weight, memory_format=th.contiguous_format)
            nn.init.orthogonal_(weight, gain=gain)
            module.weight.copy_(weight)
            if module.bias is not None:
                module.bias.zero_()


class MAPPOPolicy(MultiAgentPolicy):
    """
    The MAPPO agent: actor encoder and head, value encoder and head, value normaliser (see the module docstring).

    :param observation_space: One agent's observation space
    :param action_space: One agent's action space (``Discrete`` or 1-D ``Box``)
    :param lr_schedule: Learning rate schedule
    :param n_agents: Number of agents (set by the algorithm from the env)
    :param features_dim: Encoder output size per agent (actor and value encoders alike)
    :param net_arch: Hidden sizes of the actor and value MLPs after the encoders (reference: two layers of 64)
    :param share_agent_params: One set of weights for all agents (MAPPO's parameter sharing); False gives each
        agent its own actor and value weights
    :param share_features_extractor: One encoder for the actor and the value; False: each its own (the reference's).
        None (default): shared for ``CnnPolicy`` (as SB3's PPO; on pixels it learned faster at a third of the time,
        ``docs/experiments.md``), separate for ``MlpPolicy`` (the reference's vector-observation setting)
    :param ortho_init: Orthogonal initialisation (gain sqrt(2) for hidden layers, 0.01 for the action output,
        1 for the value output), as the reference and SB3's PPO
    :param log_std_init: Initial log standard deviation of the Gaussian (continuous actions)
    :param mixed_precision: Run network passes under bf16 autocast
    :param optimizer_class: Optimizer class of the actor and the value
    :param optimizer_kwargs: Optimizer keyword arguments (Adam defaults to ``eps=1e-5``, the reference's)
    """

    encoder_type = "CnnPolicy"
    agent_ids: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_agents: int = 2,
        features_dim: int = 256,
        net_arch: list[int] | None = None,
        share_agent_params: bool = True,
        share_features_extractor: bool | None = None,
        ortho_init: bool = True,
        log_std_init: float = 0.0,
        mixed_precision: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if optimizer_kwargs is None:
            optimizer_kwargs = {"eps": 1e-5} if optimizer_class is th.optim.Adam else {}
        if not isinstance(action_space, spaces.Discrete) and not (
            isinstance(action_space, spaces.Box) and len(action_space.shape) == 1
        ):
            raise TypeError(f"Unsupported action space {action_space}: MAPPO supports Discrete and 1-D Box actions.")
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            # Box actions are sampled in [-1, 1] units; SB3's ``predict`` maps them to the env's bounds (unscale_action).
            squash_output=isinstance(action_space, spaces.Box),
            normalize_images=False,
        )
        self.n_agents, self.features_dim = n_agents, features_dim
        self.net_arch = list(net_arch) if net_arch is not None else [64, 64]
        self.share_agent_params, self.ortho_init, self.log_std_init = share_agent_params, ortho_init, log_std_init
        if share_features_extractor is None:
            share_features_extractor = self.encoder_type == "CnnPolicy"
        self.share_features_extractor = share_features_extractor
        self.mixed_precision = mixed_precision
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.action_dim = int(action_space.n) if isinstance(action_space, spaces.Discrete) else int(action_space.shape[0])
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        n, shared, arch = self.n_agents, self.share_agent_params, self.net_arch
        self.register_buffer("agent_ids", th.eye(n), persistent=False)
        self.actor_encoder = make_agent_encoder(self.encoder_type, self.observation_space, n, self.features_dim, shared)
        # With a shared features extractor the value reads the actor's encoder: no module of its own, so the
        # state dict holds one set of encoder weights and one optimizer steps them.
        self.value_encoder: nn.Module | None = None
        if not self.share_features_extractor:
            self.value_encoder = make_agent_encoder(self.encoder_type, self.observation_space, n, self.features_dim, shared)
        if self.mixed_precision:
            # bf16 convolutions are fastest with channels_last weights on CPU (benchmarks/throughput.py).
            for encoder in self._encoders():
                encoder.to(memory_format=th.channels_last)  # type: ignore[call-overload]
        # Actor: own features + own id. Value: every agent's features of the copy + own id.
        self.actor_net = AgentMLP(n, self.features_dim + n, arch, self.action_dim, shared=shared)
        self.value_net = AgentMLP(n, n * self.features_dim + n, arch, 1, shared=shared)
        if not self.discrete:
            # State-independent log-std, as the reference's DiagGaussian and SB3's PPO.
            self.log_std = nn.Parameter(th.full((1 if shared else n, self.action_dim), float(self.log_std_init)))
        if self.ortho_init:
            for module in (*self._encoders(), self.actor_net, self.value_net):
                module.apply(lambda m: _orthogonal_init(m, math.sqrt(2)))
            last_actor, last_value = self.actor_net[-1], self.value_net[-1]
            _orthogonal_init(last_actor, 0.01)  # near-uniform initial policy
            _orthogonal_init(last_value, 1.0)
        self.value_norm = ValueNorm()
        actor_params = [*self.actor_encoder.parameters(), *self.actor_net.parameters()]
        if not self.discrete:
            actor_params.append(self.log_std)
        # The shared encoder steps (and is clipped) with the actor; its gradient holds both losses' terms.
        value_params = [*self.value_net.parameters()]
        if self.value_encoder is not None:
            value_params = [*self.value_encoder.parameters(), *value_params]
        self.actor_optimizer = self.optimizer_class(actor_params, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        self.value_optimizer = self.optimizer_class(value_params, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_agents=self.n_agents,
            features_dim=self.features_dim,
            net_arch=self.net_arch,
            share_agent_params=self.share_agent_params,
            share_features_extractor=self.share_features_extractor,
            ortho_init=self.ortho_init,
            log_std_init=self.log_std_init,
            mixed_precision=self.mixed_precision,
        )
        return data

    def _encoders(self) -> tuple[nn.Module, ...]:
        """The distinct encoders: one when shared, the actor's and the value's otherwise."""
        if self.value_encoder is None:
            return (self.actor_encoder,)
        return (self.actor_encoder, self.value_encoder)

    # --- parameter groups ------------------------------------------------------------------------
    def actor_parameters(self) -> list[nn.Parameter]:
        """What the actor optimizer steps: the actor, and the encoder too when it is shared."""
        return [p for group in self.actor_optimizer.param_groups for p in group["params"]]

    def value_parameters(self) -> list[nn.Parameter]:
        """What the value optimizer steps: the value, with its own encoder unless the encoder is shared."""
        return [p for group in self.value_optimizer.param_groups for p in group["params"]]

    def optimize(self, loss: th.Tensor, max_grad_norm: float) -> dict[str, float]:
        """
        One step of both optimizers on ``loss``'s gradient (one backward pass: the networks share no parameter, so
        each loss term reaches only its own network), each network's gradient clipped to ``max_grad_norm`` on its
        own, as the reference.

        :return: The actor's and the value's gradient norms before clipping
        """
        optimizers = (self.actor_optimizer, self.value_optimizer)
        for optimizer in optimizers:
            optimizer.zero_grad()
        loss.backward()
        actor_norm = th.nn.utils.clip_grad_norm_(self.actor_parameters(), max_grad_norm)
        value_norm = th.nn.utils.clip_grad_norm_(self.value_parameters(), max_grad_norm)
        for optimizer in optimizers:
            optimizer.step()
        return {"actor_grad_norm": float(actor_norm), "value_grad_norm": float(value_norm)}

    # --- networks (inputs grouped by copy: (B, n, *obs_shape)) -------------------------------------
    def _with_ids(self, features: th.Tensor) -> th.Tensor:
        ids = self.agent_ids.to(features.dtype).expand(*features.shape[:-2], -1, -1)
        return th.cat([features, ids], dim=-1)

    def _features(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Actor and value features ``(B, n, features_dim)`` of ``obs``; a shared encoder runs once for both."""
        actor_features = self.actor_encoder(obs)
        if self.value_encoder is None:
            return actor_features, actor_features
        return actor_features, self.value_encoder(obs)

    def _distribution(self, features: th.Tensor) -> Distribution:
        with self.autocast():
            params = self.actor_net(self._with_ids(features)).float()
        if self.discrete:
            return Categorical(logits=params)
        std = self.log_std.float().exp().expand_as(params)
        return Normal(params, std)

    def _values(self, features: th.Tensor) -> th.Tensor:
        with self.autocast():
            joint = features.reshape(*features.shape[:-2], 1, -1).expand(*features.shape[:-2], self.n_agents, -1)
            values = self.value_net(self._with_ids(joint))
        return values.float().squeeze(-1)

    def distribution(self, obs: th.Tensor) -> Distribution:
        """Each agent's action distribution from its own observation and id only (decentralised execution)."""
        with self.autocast():
            features = self.actor_encoder(obs)
        return self._distribution(features)

    def predict_values(self, obs: th.Tensor) -> th.Tensor:
        """``(B, n, *obs_shape)`` -> ``(B, n)`` centralised values, in the value network's normalised scale."""
        with self.autocast():
            features = self._encoders()[-1](obs)
        return self._values(features)

    def _distribution_and_values(self, obs: th.Tensor) -> tuple[Distribution, th.Tensor]:
        with self.autocast():
            actor_features, value_features = self._features(obs)
        return self._distribution(actor_features), self._values(value_features)

    def log_prob_entropy(self, distribution: Distribution, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Per-agent log-probability of ``actions`` and entropy, ``(B, n)`` each (summed over Box dimensions)."""
        log_prob, entropy = distribution.log_prob(actions), distribution.entropy()
        if not self.discrete:
            log_prob, entropy = log_prob.sum(-1), entropy.sum(-1)
        return log_prob, entropy

    def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Values (normalised scale), log-probabilities and entropies of ``actions``, ``(B, n)`` each."""
        distribution, values = self._distribution_and_values(obs)
        log_prob, entropy = self.log_prob_entropy(distribution, actions)
        return values, log_prob, entropy

    @staticmethod
    def _sample(distribution: Distribution, deterministic: bool) -> th.Tensor:
        if deterministic:
            return distribution.probs.argmax(-1) if isinstance(distribution, Categorical) else distribution.mean
        return distribution.sample()

    # --- SB3 interface (flat batches, index copy * n_agents + agent) -------------------------------
    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Flat actions (Box: unclipped samples in [-1, 1] units), values (normalised scale) and log-probabilities."""
        assert isinstance(obs, th.Tensor)
        distribution, values = self._distribution_and_values(self.group_by_copy(obs))
        actions = self._sample(distribution, deterministic)
        log_prob, _ = self.log_prob_entropy(distribution, actions)
        return actions.reshape(obs.shape[0], *actions.shape[2:]), values.reshape(-1), log_prob.reshape(-1)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        assert isinstance(observation, th.Tensor)
        actions = self._sample(self.distribution(self.group_by_copy(observation)), deterministic)
        if not self.discrete:
            actions = actions.clamp(-1.0, 1.0)
        return actions.reshape(observation.shape[0], *actions.shape[2:])

    def set_training_mode(self, mode: bool) -> None:
        for module in (*self._encoders(), self.actor_net, self.value_net):
            module.train(mode)
        self.training = mode

    def env_actions(self, actions: np.ndarray) -> np.ndarray:
        """Actions as the env takes them: Box samples clipped to [-1, 1] and mapped to the env's bounds."""
        if self.discrete:
            return actions
        return self.unscale_action(np.clip(actions, -1.0, 1.0))


class CnnPolicy(MAPPOPolicy):
    """MAPPO policy with CNN encoders (pixel frames or small grids)."""

    encoder_type = "CnnPolicy"


class MlpPolicy(MAPPOPolicy):
    """MAPPO policy with MLP encoders (vector observations)."""

    encoder_type = "MlpPolicy"
