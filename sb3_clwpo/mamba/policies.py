"""
``MAMBAPolicy``: every network of MAMBA, so that ``model.policy`` alone is the complete, savable agent.

The world model (``world_model.py``), one actor per agent on its own features ``f^i = [h^i, z^i]``
(agent-batched MLPs; ``share_agent_params=True`` gives the reference's single shared actor) and the attention
critic (``critic.py``).

Execution communicates: at every step the agents' ``(z^i_{t-1}, a^i_{t-1})`` embeddings pass through the world
model's attention before each agent's GRU (MAMBA Sec. 4.2), so agent ``i``'s state, and so its action, depends on
its teammates' previous latents and actions (their messages), not on its own observation alone. ``predict``
therefore needs all agents of an env copy together, which the flat SB3 batch (``copy * n_agents + agent``)
already gives. The recurrent state follows sb3-contrib ``RecurrentPPO``'s ``(obs, state, episode_start,
deterministic)`` convention: the tuple ``(h, z, a)`` of numpy arrays ``(n_envs, H)``, ``(n_envs, K * C)``,
``(n_envs, A)``.
"""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule

from sb3_clwpo.common.distributions import ActionSample, CategoricalHead
from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.policies import MultiAgentPolicy
from sb3_clwpo.mamba.critic import AttentionCritic
from sb3_clwpo.mamba.world_model import MAMBAWorldModel, RSSMState

NumpyState = tuple[np.ndarray, np.ndarray, np.ndarray]


def check_discrete(action_space: spaces.Space) -> None:
    """MAMBA's actors are categorical, as the reference's (SMAC, Flatland): continuous actions are refused by name."""
    if not isinstance(action_space, spaces.Discrete):
        raise ValueError(
            f"MAMBA supports Discrete actions only, got {action_space}: its imagination trains categorical actors with "
            "PPO, as the reference (jbr-ai-labs/mamba) does. Build the env with discrete actions "
            "(`make_vec_env(..., continuous=False)`) or use CLWPO, MASAC or MAPPO for continuous ones."
        )


class MAMBAPolicy(MultiAgentPolicy):
    """
    World model, actors and attention critic of MAMBA.

    :param observation_space: One agent's observation space
    :param action_space: One agent's action space (Discrete)
    :param lr_schedule: Learning rate schedule of the actors and the critic
    :param n_agents: Number of agents (set by the algorithm from the env)
    :param embed_dim: Encoder features per agent
    :param hidden_dim: GRU size per agent
    :param n_categoricals: Number of categoricals of the stochastic latent
    :param n_classes: Classes per categorical
    :param attention_dim: Width of the transition's attention
    :param attention_layers: Encoder layers of the transition's attention
    :param attention_heads: Attention heads (transition and critic)
    :param attention_dropout: Dropout of the transition's attention
    :param mlp_dim: Hidden size of the world model's heads
    :param net_arch: Hidden sizes of the actors
    :param critic_dim: Width of the attention critic
    :param share_agent_params: One set of per-agent weights for all agents
    :param world_model_lr: Learning rate of the world model
    :param mixed_precision: Run network passes under bf16 autocast
    :param optimizer_class: Optimizer class
    :param optimizer_kwargs: Optimizer keyword arguments
    """

    encoder_type = "CnnPolicy"
    head: CategoricalHead

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_agents: int = 2,
        embed_dim: int = 256,
        hidden_dim: int = 256,
        n_categoricals: int = 32,
        n_classes: int = 32,
        attention_dim: int = 256,
        attention_layers: int = 3,
        attention_heads: int = 8,
        attention_dropout: float = 0.1,
        mlp_dim: int = 256,
        net_arch: list[int] | None = None,
        critic_dim: int = 256,
        share_agent_params: bool = False,
        world_model_lr: float = 2e-4,
        mixed_precision: bool = False,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        check_discrete(action_space)
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=False,
        )
        self.n_agents, self.share_agent_params = n_agents, share_agent_params
        self.sizes: dict[str, Any] = {
            "embed_dim": embed_dim, "hidden_dim": hidden_dim, "n_categoricals": n_categoricals, "n_classes": n_classes,
            "attention_dim": attention_dim, "attention_layers": attention_layers, "attention_heads": attention_heads,
            "attention_dropout": attention_dropout, "mlp_dim": mlp_dim,
        }  # fmt: skip
        self.net_arch = net_arch if net_arch is not None else [256, 256]
        self.critic_dim, self.world_model_lr, self.mixed_precision = critic_dim, world_model_lr, mixed_precision
        self.head = CategoricalHead(int(action_space.n))  # type: ignore[attr-defined]
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        n, shared = self.n_agents, self.share_agent_params
        self.world_model = MAMBAWorldModel(
            self.encoder_type, self.observation_space, n, self.head.action_dim, shared=shared, **self.sizes
        )
        if self.mixed_precision:
            # bf16 convolutions are fastest with channels_last weights on CPU (benchmarks/throughput.py).
            self.world_model.encoder.to(memory_format=th.channels_last)  # type: ignore[call-overload]
        feature_dim = self.world_model.feature_dim
        self.actor = AgentMLP(n, feature_dim, self.net_arch, self.head.n_outputs, shared=shared)
        self.critic = AttentionCritic(n, feature_dim, self.critic_dim, self.sizes["attention_heads"], shared)  # type: ignore[assignment]

        def make(params: Any, lr: float) -> th.optim.Optimizer:
            return self.optimizer_class(params, lr=lr, **self.optimizer_kwargs)  # type: ignore[call-arg]

        lr = lr_schedule(1)
        self.world_model_optimizer = make(self.world_model.parameters(), self.world_model_lr)
        self.actor_optimizer = make(self.actor.parameters(), lr)
        self.critic_optimizer = make(self.critic.parameters(), lr)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_agents=self.n_agents,
            net_arch=self.net_arch,
            critic_dim=self.critic_dim,
            share_agent_params=self.share_agent_params,
            world_model_lr=self.world_model_lr,
            mixed_precision=self.mixed_precision,
            **self.sizes,
        )
        return data

    # --- networks -----------------------------------------------------------------------------
    def act(self, features: th.Tensor, deterministic: bool = False) -> ActionSample:
        """Each agent's action from its own features ``f^i = [h^i, z^i]`` only."""
        return self.head.sample(self.actor_logits(features), deterministic)

    def actor_logits(self, features: th.Tensor) -> th.Tensor:
        """The actors' logits ``(..., n, A)``, fp32."""
        with self.autocast():
            return self.actor(features).float()

    def values(self, features: th.Tensor) -> th.Tensor:
        """The attention critic's ``V^i(f^1..f^n)``, ``(..., n, F) -> (..., n)``, fp32."""
        with self.autocast():
            return self.critic(features).float()

    # --- acting -------------------------------------------------------------------------------
    def initial_numpy_state(self, n_envs: int) -> NumpyState:
        widths = (self.world_model.hidden_dim, self.world_model.latent_dim, self.head.action_dim)
        return tuple(np.zeros((n_envs, width), dtype=np.float32) for width in widths)  # type: ignore[return-value]

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray,
        state: NumpyState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, NumpyState]:
        """
        One step of every agent, with communication inside each env copy (see the module docstring).

        :param observation: ``(n_envs, *obs_shape)``, ``n_envs`` a multiple of ``n_agents`` (flat order)
        :param state: ``(h, z, a)`` from the previous call, or None at the start
        :param episode_start: ``(n_envs,)`` 1 where an episode starts (the state is reset there)
        :param deterministic: Greedy actions and the latents' modes
        :return: actions ``(n_envs,)`` and the next state
        """
        self.set_training_mode(False)
        obs_tensor, _ = self.obs_to_tensor(observation)
        assert isinstance(obs_tensor, th.Tensor)
        n_envs, n = obs_tensor.shape[0], self.n_agents
        grouped = self.group_by_copy(obs_tensor)
        state = self.initial_numpy_state(n_envs) if state is None else state
        shapes = [np.shape(x) for x in state] if isinstance(state, tuple | list) else None
        if shapes is None or len(shapes) != 3 or any(len(shape) != 2 or shape[0] != n_envs for shape in shapes):
            raise ValueError(
                f"state must be the (h, z, a) tuple that predict returned for these {n_envs} envs, got "
                f"{shapes or type(state).__name__}. Pass state=None (with episode_start all ones) to start new episodes."
            )
        starts = np.zeros(n_envs) if episode_start is None else np.asarray(episode_start, dtype=np.float32)
        with th.no_grad():
            keep = th.as_tensor(1.0 - starts, dtype=th.float32, device=self.device).view(-1, n, 1)
            hidden, latent, action = (th.as_tensor(x, device=self.device).view(-1, n, x.shape[-1]) * keep for x in state)
            with self.autocast():
                embed = self.world_model.encoder(grouped)
                # The attention inside recur is where the agents of a copy exchange their messages.
                hidden, _, posterior = self.world_model.observe_step(RSSMState(hidden, latent), action, embed, deterministic)
            hidden, latent = hidden.float(), posterior.sample.float()
            sample = self.act(self.world_model.features(hidden, latent), deterministic)
        new_state: NumpyState = tuple(  # type: ignore[assignment]
            x.reshape(n_envs, -1).cpu().numpy() for x in (hidden, latent, self.head.encode(sample.action))
        )
        return sample.action.reshape(n_envs).cpu().numpy(), new_state

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """Stateless step (every index starts an episode); ``predict`` is the recurrent interface."""
        assert isinstance(observation, th.Tensor)
        actions, _ = self.predict(observation.cpu().numpy(), None, None, deterministic)
        return th.as_tensor(actions)

    def set_training_mode(self, mode: bool) -> None:
        for module in (self.world_model, self.actor, self.critic):
            module.train(mode)
        self.training = mode


class CnnPolicy(MAMBAPolicy):
    """MAMBA policy with CNN encoders (pixel frames or small grids)."""

    encoder_type = "CnnPolicy"


class MlpPolicy(MAMBAPolicy):
    """MAMBA policy with MLP encoders (vector observations)."""

    encoder_type = "MlpPolicy"
