"""
Per-agent inverse dynamics on the encoder outputs (not in the paper; opt-in, ``CLWPO(inverse_dynamics_weight=...)``).

Agent ``i``'s head predicts its own action ``a^i_t`` from its encoder outputs at both ends of the transition,
``[e^i_t, e^i_{t+1}]``; its loss trains agent ``i``'s encoder with the CVB. Why: Eq. 7 scores the agents' latents
jointly and the centralised critics read every agent's features, so one agent's encoder can leave out what only its
own actor needs. On every probed cooperative-pong model one paddle's encoder read its own paddle's height with ridge
R^2 between -0.09 and 0.39 while the critics' joint input read it at 0.56-0.89, from the other agent's encoder
(``experiments probe``; ``docs/experiments.md``). What an agent's action changes is its own body, so predicting the
action from two frames' embeddings makes the encoder keep it (as ICM's inverse model keeps the controllable part of
an observation, Pathak et al. 2017). The GRU state is left out on purpose: ``h^i_{t+1}`` is computed from
``a^i_t`` itself, so it would give the action away.
"""

import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_clwpo.clwpo.latent_world_loss import masked_mean
from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples


class InverseDynamics(nn.Module):
    """
    ``[e^i_t, e^i_{t+1}] -> a^i_t`` per agent: logits for Discrete actions, the scaled action for Box.

    :param n_agents: Number of agents
    :param embed_dim: Encoder features per agent
    :param action_dim: Width of one encoded action (the number of actions for Discrete)
    :param hidden_dim: Hidden size of each agent's MLP
    :param shared: Share the per-agent weights between agents
    """

    def __init__(self, n_agents: int, embed_dim: int, action_dim: int, hidden_dim: int = 256, shared: bool = False) -> None:
        super().__init__()
        self.mlp = AgentMLP(n_agents, 2 * embed_dim, [hidden_dim], action_dim, nn.ELU, shared=shared, layer_norm=True)

    def forward(self, embed: th.Tensor) -> th.Tensor:
        """``(B, T, n, E) -> (B, T - 1, n, A)``: the prediction of ``a^i_t`` for each transition ``t -> t + 1``."""
        return self.mlp(th.cat([embed[:, :-1], embed[:, 1:]], dim=-1)).float()


def inverse_dynamics_loss(model: InverseDynamics, embed: th.Tensor, data: MultiAgentSequenceSamples) -> th.Tensor:
    """
    Mean over valid transitions and agents of ``-log p(a^i_t | e^i_t, e^i_{t+1})`` (Discrete) or
    ``0.5 ||a^i_t - pred||^2`` (Box, on the scaled actions the buffer stores).

    :param model: The heads
    :param embed: ``(B, T, n, E)`` encoder outputs of the windows (attached: the loss trains the encoders)
    :param data: The windows; a transition ``t -> t + 1`` is valid within an episode, for the agents acting at ``t``
    :return: The scalar loss
    """
    prediction = model(embed)
    actions = data.actions[:, 1:]  # row t + 1 holds a_t
    if actions.dtype == th.long:
        errors = F.cross_entropy(prediction.flatten(0, -2), actions.flatten(), reduction="none").view(actions.shape)
    else:
        errors = 0.5 * (prediction - actions).pow(2).sum(-1)
    valid = (1.0 - data.is_first[:, 1:]).unsqueeze(-1) * data.active[:, :-1]
    return masked_mean(errors, valid)
