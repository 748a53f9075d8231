"""
MAMBA's world model: a recurrent state-space model per agent with attention across agents (Egorov & Shpilman 2022,
"Scalable Multi-Agent Model-Based Reinforcement Learning", Sec. 4.1; DreamerV2's RSSM, Hafner et al. 2021).

Per agent ``i`` (agent-batched: one kernel call for all agents, ``shared=True`` for one set of weights):

- encoder: ``e^i_t = CNN(o^i_t)`` (the package's encoders, ``common/encoders.py``);
- communication and recurrence: ``x^i = ReLU(W [z^i_{t-1}, a^i_{t-1}])``, ``m^i = Attention(x^1..x^n)_i``,
  ``h^i_t = GRU(h^i_{t-1}, m^i)``: each agent's pre-GRU embedding attends over every agent's (``attention.py``),
  so agent ``i``'s deterministic state carries what the others' latents and actions said;
- prior: ``p(z^i_t | h^i_t)``, posterior: ``q(z^i_t | h^i_t, e^i_t)``, both ``n_categoricals x n_classes``
  one-hot with straight-through gradients (``latent.py``). The posterior reads ``h^i_t``, which already holds the
  teammates' messages: the reference's posterior has no attention of its own;
- heads on the features ``[h, z]``: a pixel decoder (``ObservationDecoder``, deconvolutions back to the frames),
  and reward and continuation heads. As in the reference, the reward ``r_{t}`` and continuation ``1 - d_t`` are
  read from ``[h^i_t, z^i_{t-1}]``: the deterministic state after the action with the stochastic state before it.

Agent ``i``'s features ``f^i_t = [h^i_t, z^i_t]`` are what its actor reads (``policies.py``).
"""

from typing import NamedTuple

import torch as th
from gymnasium import spaces
from torch import nn

from sb3_clwpo.clwpo.world_model import AgentGRUCell, ObservationDecoder
from sb3_clwpo.common.encoders import AgentEncoder, make_agent_encoder
from sb3_clwpo.common.layers import AgentLinear, AgentMLP
from sb3_clwpo.mamba.attention import AgentAttention
from sb3_clwpo.mamba.latent import DiscreteLatent, straight_through_sample


class RSSMState(NamedTuple):
    """What each agent carries between steps: the GRU state ``h`` and the stochastic latent ``z`` (flat one-hots)."""

    hidden: th.Tensor  # (..., n, H)
    latent: th.Tensor  # (..., n, K * C)


class Posterior(NamedTuple):
    """One pass of the world model over ``(B, T)`` windows."""

    embed: th.Tensor  # (B, T, n, E) encoder features e^i_t
    hidden: th.Tensor  # (B, T, n, H) h^i_t
    prior_logits: th.Tensor  # (B, T, n, K * C) of p(z^i_t | h^i_t)
    post_logits: th.Tensor  # (B, T, n, K * C) of q(z^i_t | h^i_t, e^i_t)
    latent: th.Tensor  # (B, T, n, K * C) straight-through posterior samples z^i_t


class MAMBAWorldModel(nn.Module):
    """
    Encoder, communicating RSSM, decoder, reward and continuation heads (MAMBA Sec. 4.1).

    :param policy_type: ``"CnnPolicy"`` or ``"MlpPolicy"`` (chooses the encoder)
    :param observation_space: One agent's observation space
    :param n_agents: Number of agents
    :param action_dim: Width of one encoded (one-hot) action
    :param embed_dim: Encoder features per agent (the reference's ``EMBED``)
    :param hidden_dim: GRU size per agent (``DETERMINISTIC``)
    :param n_categoricals: Number of categoricals of ``z`` (``N_CATEGORICALS``)
    :param n_classes: Classes per categorical (``N_CLASSES``)
    :param attention_dim: Width of the pre-GRU embeddings and the attention (``MODEL_HIDDEN``)
    :param attention_layers: Encoder layers of the transition's attention (3 in the reference)
    :param attention_heads: Attention heads (8 in the reference)
    :param attention_dropout: Dropout of the transition's attention (0.1 in the reference)
    :param mlp_dim: Hidden size of the latent and output heads (``HIDDEN``)
    :param shared: Share the per-agent weights between agents
    """

    def __init__(
        self,
        policy_type: str,
        observation_space: spaces.Space,
        n_agents: int,
        action_dim: int,
        embed_dim: int = 256,
        hidden_dim: int = 256,
        n_categoricals: int = 32,
        n_classes: int = 32,
        attention_dim: int = 256,
        attention_layers: int = 3,
        attention_heads: int = 8,
        attention_dropout: float = 0.1,
        mlp_dim: int = 256,
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.n_agents, self.action_dim, self.hidden_dim = n_agents, action_dim, hidden_dim
        self.n_categoricals, self.latent_dim = n_categoricals, n_categoricals * n_classes
        self.encoder: AgentEncoder = make_agent_encoder(policy_type, observation_space, n_agents, embed_dim, shared)
        self.rnn_input = nn.Sequential(AgentLinear(n_agents, self.latent_dim + action_dim, attention_dim, shared), nn.ReLU())
        self.attention = AgentAttention(n_agents, attention_dim, attention_layers, attention_heads, attention_dropout)
        self.gru = AgentGRUCell(n_agents, attention_dim, hidden_dim, shared)
        self.prior_head = AgentMLP(n_agents, hidden_dim, [mlp_dim], self.latent_dim, shared=shared)
        self.posterior_head = AgentMLP(n_agents, hidden_dim + embed_dim, [mlp_dim], self.latent_dim, shared=shared)
        feature_dim = self.feature_dim
        assert isinstance(observation_space, spaces.Box)
        self.decoder = ObservationDecoder(observation_space, n_agents, feature_dim, mlp_dim)
        self.reward = AgentMLP(n_agents, feature_dim, [mlp_dim, mlp_dim], 1, nn.ELU, shared)
        self.continuation = AgentMLP(n_agents, feature_dim, [mlp_dim, mlp_dim], 1, nn.ELU, shared)

    @property
    def feature_dim(self) -> int:
        """Width of one agent's features ``f^i = [h^i, z^i]``."""
        return self.hidden_dim + self.latent_dim

    def initial_state(self, batch: int, device: th.device) -> RSSMState:
        n = self.n_agents
        return RSSMState(
            th.zeros(batch, n, self.hidden_dim, device=device), th.zeros(batch, n, self.latent_dim, device=device)
        )

    @staticmethod
    def features(hidden: th.Tensor, latent: th.Tensor) -> th.Tensor:
        """Agent features ``f^i = [h^i, z^i]``, ``(..., n, H + K * C)``, in fp32."""
        return th.cat([hidden.float(), latent.float()], dim=-1)

    def messages(self, latent: th.Tensor, action: th.Tensor) -> th.Tensor:
        """
        The GRU inputs ``m^i``: each agent's embedding of ``(z^i, a^i)``, mixed across agents by attention.

        This is the communication of MAMBA (Sec. 4.2): ``m^i`` depends on every agent's latent and action.

        :param latent: ``(..., n, K * C)`` the agents' stochastic latents
        :param action: ``(..., n, A)`` their encoded actions
        :return: ``(..., n, attention_dim)``
        """
        embedded = self.rnn_input(th.cat([latent, action.to(latent.dtype)], dim=-1))
        return self.attention(embedded)

    def recur(self, state: RSSMState, action: th.Tensor) -> th.Tensor:
        """``h^i_t = GRU(h^i_{t-1}, m^i)``, the deterministic step of the transition, for all agents at once."""
        return self.gru(self.messages(state.latent, action), state.hidden)

    def prior(self, hidden: th.Tensor, deterministic: bool = False) -> DiscreteLatent:
        """``p(z^i_t | h^i_t)``: a straight-through sample and its logits."""
        return straight_through_sample(self.prior_head(hidden), self.n_categoricals, deterministic)

    def posterior(self, hidden: th.Tensor, embed: th.Tensor, deterministic: bool = False) -> DiscreteLatent:
        """``q(z^i_t | h^i_t, e^i_t)``: a straight-through sample and its logits."""
        return straight_through_sample(
            self.posterior_head(th.cat([hidden, embed.to(hidden.dtype)], dim=-1)), self.n_categoricals, deterministic
        )

    def imagine_step(self, state: RSSMState, action: th.Tensor) -> RSSMState:
        """One step of the transition (prior) from ``state`` under the joint ``action``: imagination's model."""
        hidden = self.recur(state, action)
        return RSSMState(hidden, self.prior(hidden).sample.to(hidden.dtype))

    def observe_step(
        self, state: RSSMState, action: th.Tensor, embed: th.Tensor, deterministic: bool = False
    ) -> tuple[th.Tensor, th.Tensor, DiscreteLatent]:
        """
        One filtering step: ``h_t`` from the previous state and actions (with communication), then ``q(z_t | h_t, e_t)``.

        :return: ``h_t``, the prior logits and the posterior sample
        """
        hidden = self.recur(state, action)
        return hidden, self.prior_head(hidden).float(), self.posterior(hidden, embed, deterministic)

    def observe(self, obs: th.Tensor, prev_actions: th.Tensor, is_first: th.Tensor) -> Posterior:
        """
        The posterior over ``(B, T)`` windows: one encoder pass over all images, then the RSSM in time.

        :param obs: ``(B, T, n, *obs_shape)``
        :param prev_actions: ``(B, T, n, A)`` encoded ``a_{t-1}`` (the buffer's row layout)
        :param is_first: ``(B, T)``; the state restarts from zeros where it is 1 (and at t = 0)
        """
        embed = self.encoder(obs)
        batch, steps = obs.shape[:2]
        state = self.initial_state(batch, obs.device)
        outputs: list[tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]] = []
        for t in range(steps):
            keep = (1.0 - is_first[:, t]).view(batch, 1, 1)
            state = RSSMState(state.hidden * keep, state.latent * keep)
            hidden, prior_logits, post = self.observe_step(state, prev_actions[:, t] * keep, embed[:, t])
            outputs.append((hidden, prior_logits, post.logits, post.sample))
            state = RSSMState(hidden, post.sample.to(hidden.dtype))
        hidden, prior_logits, post_logits, latent = (th.stack(x, dim=1) for x in zip(*outputs, strict=True))
        return Posterior(embed, hidden, prior_logits, post_logits, latent)

    def reward_features(self, next_hidden: th.Tensor, latent: th.Tensor) -> th.Tensor:
        """``[h^i_{t+1}, z^i_t]``, what the reward and continuation heads read (the reference's ``imag_rew_feat``)."""
        return self.features(next_hidden, latent)

    def predict_reward(self, features: th.Tensor) -> th.Tensor:
        """Per-agent reward ``(..., n)`` from ``reward_features``."""
        return self.reward(features).float().squeeze(-1)

    def continuation_logits(self, features: th.Tensor) -> th.Tensor:
        """Per-agent logits ``(..., n)`` of ``1 - d`` (the episode goes on) from ``reward_features``."""
        return self.continuation(features).float().squeeze(-1)
