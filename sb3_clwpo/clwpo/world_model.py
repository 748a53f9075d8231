"""
CLWPO's representation model and latent world (paper Eq. 6).

Representation model, per agent ``i`` (agent-batched: one kernel call for all agents):

- f1, encoder: ``e^i_t = CNN(o^i_t)``;
- f2, GRU: ``h^i_t = GRU(h^i_{t-1}, [s^i_{t-1}, a^i_{t-1}])``;
- f3, MLP: ``s^i_t ~ N(mu, sigma)(h^i_t, e^i_t)``, the local latent;

and one shared state-inference VAE (f4): ``q(s_t | s^1_t..s^n_t)`` (encoder), ``p(s^i_t | s_t)``
(decoder), prior ``N(0, I)``; ``s_t`` is the global latent.

What the policies read (a departure from the paper, which gives agent ``i``'s actor ``s^i_t`` alone and the
critics ``s_t``): agent ``i``'s *features* ``f^i_t = [h^i_t, mu^i_t, e^i_t]``, its GRU state, the mean of its
local latent and its encoder output (``RepresentationModel.features``). Every Dreamer-family agent
(DreamerV1-V3, MAMBA) reads ``[deter, stoch]``; the encoder output is added because the joint InfoNCE of
Eq. 7 is satisfied by the agents' latents together, so one agent's own latent can leave out what its actor
needs (on cooperative pong a ridge read-out of the ball's height relative to paddle 0 had R^2 -0.04 from its
``[h, s]`` and 0.49 from its encoder output; docs/departures.md). Actors read their own agent's features
(still decentralised); critics and values read all agents' features side by side. Imagination carries each
agent's ``h^i`` forward with the same GRU step (``recur``) and predicts ``e^i`` from ``[h^i, s^i]`` with
the embedding head (``predict_embed``), trained on real data with the CVB.

Latent world: transition ``p(s_t | s_{t-1}, a_{t-1})`` on the global latent, a reward head with one
output per agent, a continuation head (``1 - terminated``), and the "state model" of Eq. 7 that the
contrastive term needs (projections of ``s_t`` and of the joint observation embedding). With
``contrastive=False`` a pixel decoder replaces the state model (CLWPO-rec_obs).
"""

from typing import NamedTuple

import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from torch import nn

from sb3_clwpo.common.encoders import AgentEncoder, is_pixel_space, make_agent_encoder
from sb3_clwpo.common.layers import AgentLinear, AgentMLP

MIN_STD = 0.1
MAX_LOCAL_STD = 1.0


def symlog(x: th.Tensor) -> th.Tensor:
    """``sign(x) log(1 + |x|)``: the reward head's target scale (DreamerV3), so heavy-tailed rewards do not swamp the CVB."""
    return th.sign(x) * th.log1p(x.abs())


def symexp(x: th.Tensor) -> th.Tensor:
    """Inverse of ``symlog``."""
    return th.sign(x) * th.expm1(x.abs())


def _gaussian(params: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Mean and std from ``(..., 2 * d)``; a floor on std keeps KL terms well conditioned (as in Dreamer)."""
    mean, raw_std = params.float().chunk(2, dim=-1)
    return mean, F.softplus(raw_std) + MIN_STD


def layer_norm_mlp(in_features: int, hidden: int, out_features: int, layers: int = 2) -> nn.Sequential:
    modules: list[nn.Module] = []
    last = in_features
    for _ in range(layers):
        modules += [nn.Linear(last, hidden), nn.LayerNorm(hidden), nn.ELU()]
        last = hidden
    modules.append(nn.Linear(last, out_features))
    return nn.Sequential(*modules)


class AgentGRUCell(nn.Module):
    """
    ``n_agents`` GRU cells (Cho et al. 2014) as two agent-batched affine maps.

    :param n_agents: Number of agents
    :param input_size: Input size per agent
    :param hidden_size: Hidden size per agent
    :param shared: Share the weights between agents
    """

    def __init__(self, n_agents: int, input_size: int, hidden_size: int, shared: bool = False) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.input_map = AgentLinear(n_agents, input_size, 3 * hidden_size, shared)
        self.hidden_map = AgentLinear(n_agents, hidden_size, 3 * hidden_size, shared)

    def forward(self, x: th.Tensor, h: th.Tensor) -> th.Tensor:
        reset_x, update_x, new_x = self.input_map(x).chunk(3, dim=-1)
        reset_h, update_h, new_h = self.hidden_map(h).chunk(3, dim=-1)
        reset = th.sigmoid(reset_x + reset_h)
        update = th.sigmoid(update_x + update_h)
        candidate = th.tanh(new_x + reset * new_h)
        return (1.0 - update) * candidate + update * h


class AgentState(NamedTuple):
    """What each agent carries between env steps: GRU state, last local latent, last action (encoded)."""

    hidden: th.Tensor  # (N, n, H)
    latent: th.Tensor  # (N, n, Z)
    action: th.Tensor  # (N, n, A)


class Posterior(NamedTuple):
    """One pass of the representation model over ``(B, T)`` windows."""

    embed: th.Tensor  # (B, T, n, E) encoder features e^i_t
    hidden: th.Tensor  # (B, T, n, H) GRU states h^i_t
    local_mean: th.Tensor  # (B, T, n, Z)
    local_std: th.Tensor
    local: th.Tensor  # (B, T, n, Z) samples s^i_t
    global_mean: th.Tensor  # (B, T, G)
    global_std: th.Tensor
    global_latent: th.Tensor  # (B, T, G) samples s_t
    policy_global: th.Tensor  # (B, T, G) the VAE encoder's mean on the local means: the critics' noise-free s_t


class RepresentationModel(nn.Module):
    """
    f1-f4 of Eq. 6.

    :param policy_type: ``"CnnPolicy"`` or ``"MlpPolicy"`` (chooses the encoder)
    :param observation_space: One agent's observation space
    :param n_agents: Number of agents
    :param action_dim: Width of one encoded action
    :param embed_dim: Encoder features per agent
    :param hidden_dim: GRU size per agent
    :param local_dim: Local latent size
    :param global_dim: Global latent size
    :param mlp_dim: Hidden size of the MLPs
    :param shared: Share per-agent weights between agents
    """

    def __init__(
        self,
        policy_type: str,
        observation_space: spaces.Space,
        n_agents: int,
        action_dim: int,
        embed_dim: int = 128,
        hidden_dim: int = 128,
        local_dim: int = 32,
        global_dim: int = 64,
        mlp_dim: int = 256,
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.n_agents, self.action_dim, self.hidden_dim, self.local_dim = n_agents, action_dim, hidden_dim, local_dim
        self.encoder: AgentEncoder = make_agent_encoder(policy_type, observation_space, n_agents, embed_dim, shared)
        self.gru = AgentGRUCell(n_agents, local_dim + action_dim, hidden_dim, shared)
        self.local_head = AgentMLP(n_agents, hidden_dim + embed_dim, [mlp_dim], 2 * local_dim, nn.ELU, shared)
        self.vae_encoder = layer_norm_mlp(n_agents * local_dim, mlp_dim, 2 * global_dim)
        self.vae_decoder = layer_norm_mlp(global_dim, mlp_dim, n_agents * local_dim)
        # e^i from [h^i, s^i], for the features of imagined states (which have no observation).
        self.embed_head = AgentMLP(n_agents, hidden_dim + local_dim, [mlp_dim], embed_dim, nn.ELU, shared)
        self.embed_dim = embed_dim

    def initial_state(self, batch: int, device: th.device) -> AgentState:
        n = self.n_agents
        return AgentState(
            th.zeros(batch, n, self.hidden_dim, device=device),
            th.zeros(batch, n, self.local_dim, device=device),
            th.zeros(batch, n, self.action_dim, device=device),
        )

    @property
    def feature_dim(self) -> int:
        """Width of one agent's features ``f^i = [h^i, s^i, e^i]``."""
        return self.hidden_dim + self.local_dim + self.embed_dim

    def features(self, hidden: th.Tensor, local: th.Tensor, embed: th.Tensor) -> th.Tensor:
        """Agent features ``f^i = [h^i, s^i, e^i]``: ``(..., n, H + Z + E)`` from the three parts, in fp32."""
        return th.cat([hidden.float(), local.float(), embed.float()], dim=-1)

    def predict_embed(self, hidden: th.Tensor, local: th.Tensor) -> th.Tensor:
        """The embedding head: ``e^i`` predicted from ``[h^i, s^i]``, ``(..., n, H), (..., n, Z) -> (..., n, E)``."""
        return th.tanh(self.embed_head(th.cat([hidden, local.to(hidden.dtype)], dim=-1)))

    def recur(self, hidden: th.Tensor, local: th.Tensor, action: th.Tensor) -> th.Tensor:
        """One step of the GRU (f2), on real or imagined ``s^i`` and ``a^i``: ``h^i_{t+1} = GRU(h^i_t, [s^i_t, a^i_t])``."""
        return self.gru(th.cat([local, action.to(local.dtype)], dim=-1), hidden)

    def local_step(self, embed: th.Tensor, state: AgentState, sample: bool = True) -> tuple[th.Tensor, ...]:
        """One GRU + MLP step from ``e^i_t`` and the previous state; returns (h, mean, std, s)."""
        hidden = self.recur(state.hidden, state.latent, state.action)
        mean, raw_std = self.local_head(th.cat([hidden, embed.to(hidden.dtype)], dim=-1)).float().chunk(2, dim=-1)
        # Bounded like the encoder output: nothing in Eq. 7 penalises the local latents' scale (the KL terms act
        # on the global latent), and under the critics' and the embedding head's gradients it drifted until the
        # VAE's reconstruction of it (vae_rec) grew from 10 to 350 and swamped the encoder's other signals.
        mean = th.tanh(mean)
        # The std is bounded too (in [MIN_STD, MAX_LOCAL_STD], the scale of the tanh-bounded mean): no KL term
        # reaches it, and when it grew unbounded on pistonball_5 the samples that the VAE, the reward head and the
        # transition KL read turned to noise (vae_rec spiking from ~10 to 500-1100 while the runs degraded).
        std = MIN_STD + (MAX_LOCAL_STD - MIN_STD) * th.sigmoid(raw_std)
        latent = mean + std * th.randn_like(std) if sample else mean
        return hidden, mean, std, latent

    def infer_global(self, local: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """VAE encoder ``q(s_t | s^1_t..s^n_t)``: mean and std of the global latent."""
        return _gaussian(self.vae_encoder(local.flatten(-2)))

    def decode_local(self, global_latent: th.Tensor) -> th.Tensor:
        """VAE decoder ``p(s^i_t | s_t)`` (its mean): ``(..., G) -> (..., n, Z)``."""
        return self.vae_decoder(global_latent).unflatten(-1, (self.n_agents, self.local_dim))

    def observe(self, obs: th.Tensor, prev_actions: th.Tensor, is_first: th.Tensor) -> Posterior:
        """
        The posterior over ``(B, T)`` windows: one encoder pass over all images, then the GRU in time.

        :param obs: ``(B, T, n, *obs_shape)``
        :param prev_actions: ``(B, T, n, A)`` encoded ``a_{t-1}`` (the buffer's row layout)
        :param is_first: ``(B, T)``; the recurrent state restarts where it is 1 (and at t = 0)
        """
        embed = self.encoder(obs)
        batch, steps = obs.shape[:2]
        state = self.initial_state(batch, obs.device)
        outputs: list[tuple[th.Tensor, ...]] = []
        for t in range(steps):
            keep = (1.0 - is_first[:, t]).view(batch, 1, 1)
            # a_{t-1} of row t is already zero at episode starts; the GRU state and latent are reset here.
            state = AgentState(state.hidden * keep, state.latent * keep, prev_actions[:, t] * keep)
            hidden, mean, std, latent = self.local_step(embed[:, t], state)
            outputs.append((hidden, mean, std, latent))
            # The recurrence reads the local mean, as acting does (``predict``), so that training and
            # execution see the same GRU inputs; the samples feed the VAE and the CVB terms.
            state = AgentState(hidden, mean, state.action)
        hidden, local_mean, local_std, local = (th.stack(x, dim=1) for x in zip(*outputs, strict=True))
        global_mean, global_std = self.infer_global(local)
        global_latent = global_mean + global_std * th.randn_like(global_std)
        policy_global = self.infer_global(local_mean)[0]
        return Posterior(embed, hidden, local_mean, local_std, local, global_mean, global_std, global_latent, policy_global)


class LatentWorld(nn.Module):
    """
    Transition, reward, continuation and the contrastive state model (or a pixel decoder).

    :param n_agents: Number of agents
    :param action_dim: Width of one encoded action
    :param global_dim: Global latent size
    :param embed_dim: Encoder features per agent (for the joint observation embedding)
    :param mlp_dim: Hidden size
    :param contrast_dim: Size of the contrastive projections
    :param decoder_target: Observation space to reconstruct when not contrastive (None: contrastive)
    :param local_dim: Local latent size (input of the pixel decoder)
    :param hidden_dim: GRU size (input of the pixel decoder)
    """

    def __init__(
        self,
        n_agents: int,
        action_dim: int,
        global_dim: int,
        embed_dim: int,
        mlp_dim: int = 256,
        contrast_dim: int = 128,
        decoder_target: spaces.Box | None = None,
        local_dim: int = 32,
        hidden_dim: int = 128,
    ) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.transition = layer_norm_mlp(global_dim + n_agents * action_dim, mlp_dim, 2 * global_dim)
        self.reward = layer_norm_mlp(global_dim, mlp_dim, n_agents)
        self.continuation = layer_norm_mlp(global_dim, mlp_dim, 1)
        self.contrastive = decoder_target is None
        if self.contrastive:
            self.state_projection = layer_norm_mlp(global_dim, mlp_dim, contrast_dim, layers=1)
            self.obs_projection = layer_norm_mlp(n_agents * embed_dim, mlp_dim, contrast_dim, layers=1)
        else:
            assert decoder_target is not None
            self.decoder = ObservationDecoder(decoder_target, n_agents, hidden_dim + local_dim, mlp_dim)

    def contrastive_anchors(self, global_latent: th.Tensor) -> th.Tensor:
        """InfoNCE's anchors (Eq. 7): ``(B, T, global_dim) -> (B * T, contrast_dim)``."""
        return self.state_projection(global_latent).flatten(0, 1)

    def contrastive_candidates(self, embed: th.Tensor) -> th.Tensor:
        """InfoNCE's candidates, the joint observation embeddings: ``(B, T, n, embed_dim) -> (B * T, contrast_dim)``."""
        return self.obs_projection(embed.flatten(-2)).flatten(0, 1)

    def prior(self, global_latent: th.Tensor, joint_action: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``p(s_t | s_{t-1}, a_{t-1})``: mean and std. ``joint_action`` is ``(..., n, A)`` encoded."""
        return _gaussian(self.transition(th.cat([global_latent, joint_action.flatten(-2).to(global_latent.dtype)], dim=-1)))

    def step(self, global_latent: th.Tensor, joint_action: th.Tensor) -> th.Tensor:
        """A reparameterised sample of the next global latent (imagination)."""
        mean, std = self.prior(global_latent, joint_action)
        return mean + std * th.randn_like(std)

    def predict_reward(self, global_latent: th.Tensor) -> th.Tensor:
        """Per-agent reward in env units (the head is trained on ``symlog`` rewards)."""
        return symexp(self.reward(global_latent).float())


class ObservationDecoder(nn.Module):
    """
    Reconstructs each agent's observation from ``[h^i_t, s^i_t]`` (CLWPO-rec_obs ablation, ``contrastive=False``).

    One decoder is shared by the agents, told apart by a one-hot id; pixels use transposed convolutions
    mirroring the encoder, other observations an MLP.
    """

    eye: th.Tensor

    def __init__(self, observation_space: spaces.Box, n_agents: int, in_features: int, mlp_dim: int) -> None:
        super().__init__()
        self.obs_shape = tuple(observation_space.shape)
        self.pixels = is_pixel_space(observation_space)
        self.register_buffer("eye", th.eye(n_agents), persistent=False)
        if self.pixels:
            channels, height, width = self.obs_shape
            self.fc = nn.Linear(in_features + n_agents, 64 * (height // 16) * (width // 16))
            self.deconv = nn.Sequential(
                nn.ConvTranspose2d(64, 64, 4, 2, 1), nn.ELU(),
                nn.ConvTranspose2d(64, 32, 4, 2, 1), nn.ELU(),
                nn.ConvTranspose2d(32, 32, 4, 2, 1), nn.ELU(),
                nn.ConvTranspose2d(32, channels, 4, 2, 1),
            )  # fmt: skip
        else:
            self.mlp = layer_norm_mlp(in_features + n_agents, mlp_dim, int(th.tensor(self.obs_shape).prod()))

    def forward(self, features: th.Tensor) -> th.Tensor:
        """``(..., n, in) -> (..., n, *obs_shape)`` in [0, 1] units for pixels."""
        lead = features.shape[:-1]
        ids = self.eye.to(features.dtype).expand(*lead[:-1], -1, -1)
        x = th.cat([features, ids], dim=-1).flatten(0, -2)
        if self.pixels:
            _, height, width = self.obs_shape
            # channels_last: the transposed convolutions ran forward and backward in 0.52x the time of the default
            # layout for 800 frames (benchmarks/update_kernels.py). The frames returned keep its strides (not contiguous).
            x = self.fc(x).view(-1, 64, height // 16, width // 16).contiguous(memory_format=th.channels_last)
            x = self.deconv(x)
            x = F.interpolate(x, size=(height, width)) if x.shape[-2:] != (height, width) else x
        else:
            x = self.mlp(x)
        return x.reshape(*lead, *self.obs_shape)
