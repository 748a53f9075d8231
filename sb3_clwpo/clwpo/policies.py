"""
``CLWPOPolicy``: every network of CLWPO, so that ``model.policy`` alone is the complete, savable agent.

Acting is decentralised (CTDE): agent ``i`` uses only its own observation, its own GRU state and its
actor on its own features ``f^i_t = [h^i_t, s^i_t, e^i_t]`` (GRU state, local-latent mean and encoder output,
``world_model.py``);
critics and values are centralised over every agent's features. The recurrent state lives per flat env index and ``predict``
follows sb3-contrib ``RecurrentPPO``'s ``(obs, state, episode_start, deterministic)`` convention; the
state is the tuple ``(h, s, a)`` of numpy arrays ``(n_envs, H)``, ``(n_envs, Z)``, ``(n_envs, A)``.
"""

import functools
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule

from sb3_clwpo.clwpo.world_model import AgentState, LatentWorld, RepresentationModel, layer_norm_mlp
from sb3_clwpo.common.attention_critic import DEFAULT_CRITIC_TYPE, make_critic
from sb3_clwpo.common.distributions import ActionSample, CategoricalHead, make_action_head
from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.policies import MultiAgentPolicy

NumpyState = tuple[np.ndarray, np.ndarray, np.ndarray]


class CLWPOPolicy(MultiAgentPolicy):
    """
    Representation model, latent world, actors, teammate models, critics and value functions of CLWPO.

    :param observation_space: One agent's observation space
    :param action_space: One agent's action space (Discrete or 1-D Box)
    :param lr_schedule: Learning rate schedule (actors, critics, values, teammate models)
    :param n_agents: Number of agents (set by the algorithm from the env)
    :param embed_dim: Encoder features per agent (f1). The paper gives no sizes; 128 (with 128-unit ``net_arch``)
        learned pistonball_5 and cooperative pong at least as fast as 256 did, at 0.59x (pistonball_5) to 0.76x
        (pong) the update time (docs/experiments.md, "Lean heads")
    :param hidden_dim: GRU size per agent (f2)
    :param local_dim: Local latent size s^i (f3)
    :param global_dim: Global latent size s (f4)
    :param mlp_dim: Hidden size of the world-model MLPs
    :param net_arch: Hidden sizes of actors, teammate models, critics and values (default ``[128, 128]``)
    :param contrastive: InfoNCE state model (True) or pixel reconstruction (False, CLWPO-rec_obs)
    :param share_agent_params: One set of per-agent weights for all agents (critics included: then one critic network;
        the critics and the actor tell the agents apart by a one-hot id)
    :param world_model_lr: Learning rate of the representation model and latent world
    :param critic_type: ``"attention"``: each agent's critic reads its own features and an attention summary of
        its teammates (linear in the team); ``"joint"``: every agent's features side by side (``n^2`` in the team;
        ``common/attention_critic.py``)
    :param mixed_precision: Run network passes under bf16 autocast
    :param optimizer_class: Optimizer class
    :param optimizer_kwargs: Optimizer keyword arguments
    """

    encoder_type = "CnnPolicy"
    agent_ids: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_agents: int = 2,
        embed_dim: int = 128,
        hidden_dim: int = 128,
        local_dim: int = 32,
        global_dim: int = 64,
        mlp_dim: int = 256,
        net_arch: list[int] | None = None,
        contrastive: bool = True,
        share_agent_params: bool = False,
        world_model_lr: float = 3e-4,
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
        self.n_agents = n_agents
        self.embed_dim, self.hidden_dim, self.local_dim, self.global_dim, self.mlp_dim = (
            embed_dim, hidden_dim, local_dim, global_dim, mlp_dim,
        )  # fmt: skip
        # Every agent's critic reads all agents' features, so its first layer costs n^2 * (h + s + e) * width FLOPs per
        # row: 128 units and a 128-d e^i cut a pistonball_5 update from 0.78 to 0.46 s without slower learning.
        self.net_arch = net_arch if net_arch is not None else [128, 128]
        self.contrastive, self.share_agent_params = contrastive, share_agent_params
        self.critic_type = critic_type
        self.world_model_lr, self.mixed_precision = world_model_lr, mixed_precision
        self.head = make_action_head(action_space)
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        n, shared, action_dim = self.n_agents, self.share_agent_params, self.head.action_dim
        self.representation = RepresentationModel(
            self.encoder_type, self.observation_space, n, action_dim,
            self.embed_dim, self.hidden_dim, self.local_dim, self.global_dim, self.mlp_dim, shared,
        )  # fmt: skip
        if self.mixed_precision:
            # bf16 convolutions are fastest with channels_last weights on CPU (benchmarks/throughput.py).
            self.representation.encoder.to(memory_format=th.channels_last)  # type: ignore[call-overload]
        decoder_target = None if self.contrastive else self.observation_space
        self.world = LatentWorld(
            n, action_dim, self.global_dim, self.embed_dim, self.mlp_dim,
            decoder_target=decoder_target, local_dim=self.local_dim, hidden_dim=self.hidden_dim,  # type: ignore[arg-type]
        )  # fmt: skip
        feature_dim = self.representation.feature_dim
        # LayerNorm in the hidden layers keeps the heads well conditioned whatever the features' scale (DreamerV3).
        # A shared actor tells the agents apart by a one-hot id (MAPPO's parameter sharing): teammates can see alike.
        actor_input = feature_dim + (n if shared else 0)
        self.actor = AgentMLP(n, actor_input, self.net_arch, self.head.n_outputs, shared=shared, layer_norm=True)
        self.register_buffer("agent_ids", th.eye(n), persistent=False)
        # The model of teammate j (Eq. 8-9) is network j, used by every agent i != j. Agent i's own models pi_hat_{i->j}
        # of the paper would be n - 1 copies of each: trained on the same (f^j, a^j) with the same loss, they differ
        # only in their initialisation, and their n^2 networks took 16-19% of a 20-agent update (docs/departures.md).
        self.teammates = AgentMLP(n, feature_dim, self.net_arch, self.head.n_outputs, layer_norm=True)
        self.register_load_state_dict_pre_hook(_one_model_per_teammate)
        n_q = self.head.n_actions if isinstance(self.head, CategoricalHead) else 1
        # Agent i's twin critics Q^m_{w_i} (Eq. 3-4) over (every agent's features, teammates' actions, agent id): one
        # network per agent, as the paper's w_i. One network shared by all agents (0.2.0a0 before screen 24) left the
        # failing pistonball seeds' critics with action gaps below the temperature (docs/experiments.md).
        self.critic = make_critic(self.critic_type, n, feature_dim, action_dim, n_q, self.net_arch, 2, shared)
        self.critic_target = make_critic(self.critic_type, n, feature_dim, action_dim, n_q, self.net_arch, 2, shared)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        # State values v_psi_i of Eq. 12 on every agent's features, one output per agent, with a slow target.
        self.value = layer_norm_mlp(n * feature_dim, self.net_arch[0], n, layers=len(self.net_arch))
        self.value_target = layer_norm_mlp(n * feature_dim, self.net_arch[0], n, layers=len(self.net_arch))
        self.value_target.load_state_dict(self.value.state_dict())
        self.value_target.requires_grad_(False)

        def make(params: Any, lr: float) -> th.optim.Optimizer:
            return self.optimizer_class(params, lr=lr, **self.optimizer_kwargs)  # type: ignore[call-arg]

        lr = lr_schedule(1)
        self.world_model_optimizer = make([*self.representation.parameters(), *self.world.parameters()], self.world_model_lr)
        self.teammate_optimizer = make(self.teammates.parameters(), lr)
        self.teammate_optimizer.register_load_state_dict_pre_hook(
            functools.partial(_one_adam_state_per_teammate, n_agents=self.n_agents)
        )
        self.critic_optimizer = make(self.critic.parameters(), lr)
        self.actor_optimizer = make(self.actor.parameters(), lr)
        self.value_optimizer = make(self.value.parameters(), lr)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_agents=self.n_agents,
            embed_dim=self.embed_dim,
            hidden_dim=self.hidden_dim,
            local_dim=self.local_dim,
            global_dim=self.global_dim,
            mlp_dim=self.mlp_dim,
            net_arch=self.net_arch,
            contrastive=self.contrastive,
            share_agent_params=self.share_agent_params,
            critic_type=self.critic_type,
            world_model_lr=self.world_model_lr,
            mixed_precision=self.mixed_precision,
        )
        return data

    # --- networks -----------------------------------------------------------------------------
    def actor_params(self, features: th.Tensor) -> th.Tensor:
        """The action distributions' parameters of every agent from its own features (bf16 under autocast)."""
        if self.share_agent_params:
            features = th.cat([features, self.agent_ids.to(features.dtype).expand(*features.shape[:-1], -1)], dim=-1)
        with self.autocast():
            return self.actor(features)

    def act(self, features: th.Tensor, deterministic: bool = False) -> ActionSample:
        """Each agent's action from its own features ``f^i = [h^i, s^i, e^i]`` only (decentralised execution)."""
        return self.head.sample(self.actor_params(features), deterministic)

    def teammate_params(self, features: th.Tensor) -> th.Tensor:
        """
        Agent i's model of teammate j on ``features[..., i, j, :]``: ``(..., n_i, n_j, F) -> (..., n_i, n_j, k)``.

        In imagination row i holds the features of agent i's own imagined trajectory. On real data every agent reads
        the same ``f^j``: pass ``(..., n_j, F)`` and get ``(..., n_j, k)``, the same for every agent i.
        """
        with self.autocast():
            return self.teammates(features).float()

    # --- acting -------------------------------------------------------------------------------
    def initial_numpy_state(self, n_envs: int) -> NumpyState:
        return (
            np.zeros((n_envs, self.hidden_dim), dtype=np.float32),
            np.zeros((n_envs, self.local_dim), dtype=np.float32),
            np.zeros((n_envs, self.head.action_dim), dtype=np.float32),
        )

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray,
        state: NumpyState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, NumpyState]:
        """
        One decentralised step for every flat env index.

        :param observation: ``(n_envs, *obs_shape)``, ``n_envs`` a multiple of ``n_agents`` (flat order)
        :param state: ``(h, s, a)`` from the previous call, or None at the start
        :param episode_start: ``(n_envs,)`` 1 where an episode starts (the state is reset there)
        :param deterministic: Greedy actions and mean latents
        :return: actions ``(n_envs,)`` or ``(n_envs, act_dim)`` (unscaled for Box), and the next state
        """
        self.set_training_mode(False)
        obs_tensor, _ = self.obs_to_tensor(observation)
        assert isinstance(obs_tensor, th.Tensor)
        n_envs, n = obs_tensor.shape[0], self.n_agents
        grouped = self.group_by_copy(obs_tensor)
        if state is None:
            state = self.initial_numpy_state(n_envs)
        elif len(state) != 3 or any(np.shape(x)[0] != n_envs for x in state):
            shapes = [np.shape(x) for x in state] if isinstance(state, tuple | list) else type(state).__name__
            raise ValueError(
                f"state must be the (h, s, a) tuple that predict returned for these {n_envs} envs, got {shapes}. "
                "Pass state=None (with episode_start all ones) to start new episodes, e.g. after changing the number of envs."
            )
        keep = 1.0 - (np.zeros(n_envs) if episode_start is None else np.asarray(episode_start, dtype=np.float32))
        with th.no_grad():
            keep_t = th.as_tensor(keep, dtype=th.float32, device=self.device).view(-1, n, 1)
            agent_state = AgentState(*(th.as_tensor(x, device=self.device).view(-1, n, x.shape[-1]) * keep_t for x in state))
            with self.autocast():
                embed = self.representation.encoder(grouped)
            # Actors are trained on the local means, so they act on them; exploration comes from the actor.
            hidden, _, _, latent = self.representation.local_step(embed.float(), agent_state, sample=False)
            sample = self.act(self.representation.features(hidden, latent, embed), deterministic)
        action = sample.action.reshape(n_envs, *sample.action.shape[2:]).cpu().numpy()
        new_state: NumpyState = (
            hidden.reshape(n_envs, -1).cpu().numpy(),
            latent.reshape(n_envs, -1).cpu().numpy(),
            self.head.encode(sample.action).reshape(n_envs, -1).cpu().numpy(),
        )
        if isinstance(self.action_space, spaces.Box):
            action = self.unscale_action(action)
        return action, new_state

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """Stateless step (every index starts an episode); ``predict`` is the recurrent interface."""
        assert isinstance(observation, th.Tensor)
        actions, _ = self.predict(observation.cpu().numpy(), None, None, deterministic)
        return th.as_tensor(actions)

    def set_training_mode(self, mode: bool) -> None:
        for module in (self.representation, self.world, self.actor, self.teammates, self.critic, self.value):
            module.train(mode)
        self.training = mode


def _kept_pairs(n: int) -> th.Tensor:
    """Of 0.2.0a0's ``n^2`` per-pair networks (agent i's model of j at ``i * n + j``), agent ``(j + 1) % n``'s of each j."""
    return th.tensor([((j + 1) % n) * n + j for j in range(n)])


def _is_per_pair(saved: th.Tensor, current: th.Tensor, n: int) -> bool:
    """Whether ``saved`` is the per-pair (``n^2`` rows) version of an agent-batched ``current`` (``n`` rows)."""
    # Only the agent-batched weights and biases have an agent axis; LayerNorm's are per unit (1-D).
    return n > 1 and current.dim() > 1 and current.shape[0] == n and saved.shape == (n * n, *current.shape[1:])


def _one_model_per_teammate(module: "CLWPOPolicy", state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
    """
    Load a policy saved with one teammate model per pair (0.2.0a0): keep agent ``(j + 1) % n``'s model of each ``j``.

    Any one of the ``n - 1`` models of ``j`` was trained on all of ``j``'s data, so it is a model of ``j``.
    """
    n = module.n_agents
    for name, tensor in module.teammates.state_dict().items():
        saved = state_dict.get(f"{prefix}teammates.{name}")
        if saved is not None and _is_per_pair(saved, tensor, n):
            state_dict[f"{prefix}teammates.{name}"] = saved[_kept_pairs(n)]


def _one_adam_state_per_teammate(optimizer: th.optim.Optimizer, state_dict: dict[str, Any], n_agents: int) -> None:
    """The teammate optimizer's side of ``_one_model_per_teammate``: its moments per pair, cut the same way."""
    params = [param for group in optimizer.param_groups for param in group["params"]]
    saved_ids = [idx for group in state_dict["param_groups"] for idx in group["params"]]
    for param, idx in zip(params, saved_ids, strict=False):
        for key, value in state_dict["state"].get(idx, {}).items():
            if isinstance(value, th.Tensor) and _is_per_pair(value, param, n_agents):
                state_dict["state"][idx][key] = value[_kept_pairs(n_agents)]


class CnnPolicy(CLWPOPolicy):
    """CLWPO policy with CNN encoders (pixel frames or small grids)."""

    encoder_type = "CnnPolicy"


class MlpPolicy(CLWPOPolicy):
    """CLWPO policy with MLP encoders (vector observations)."""

    encoder_type = "MlpPolicy"
