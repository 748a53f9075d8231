"""
Multi-agent soft actor-critic pieces shared by MASAC and CLWPO's model-free half (paper Eq. 2-5).

- ``JointCritic``: ``n_critics`` centralised critics per agent over a joint state (MASAC: every agent's
  observation features; CLWPO: the global latent ``s_t``), the teammates' actions and the agent id.
  For discrete actions it outputs one value per own action, ``Q_i(s, a^{-i}, .)``, so that the
  expectations over agent ``i``'s own policy in Eq. 2 and Eq. 4 are exact sums (discrete SAC,
  Christodoulou 2019); for continuous actions it takes the full joint action and outputs one value.
- ``soft_state_value`` / ``soft_next_value`` / ``soft_td_target``: the soft value and the target ``y_i`` of Eq. 4.
- ``soft_critic_loss`` (Eq. 3), ``soft_actor_loss`` (Eq. 2), ``temperature_loss`` (Eq. 5); ``action_gap``, a
  diagnostic of how far the critics rank an agent's own actions apart.
"""

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from torch import nn

from sb3_clwpo.common.distributions import ActionHead, ActionSample, CategoricalHead
from sb3_clwpo.common.layers import AgentMLP
from sb3_clwpo.common.masking import masked_mean


class JointCritic(nn.Module):
    """
    Centralised critics: ``(joint state (B, D), joint actions (B, n, A)) -> n_critics x (B, n, n_q)``.

    Agent ``i``'s input row is the joint state, every teammate's action (its own slot is zero for
    discrete actions and its own action for continuous ones) and a one-hot agent id (which tells
    agents apart when ``shared=True``).

    :param n_agents: Number of agents
    :param state_dim: Size of the joint state
    :param action_dim: Width of one encoded action (one-hot size or action dimension)
    :param n_q: Outputs per agent (number of discrete actions, or 1)
    :param net_arch: Hidden layer sizes
    :param n_critics: Number of critics (2: the twin critics of Eq. 2-4)
    :param shared: One critic network for all agents
    """

    eye: th.Tensor

    def __init__(
        self,
        n_agents: int,
        state_dim: int,
        action_dim: int,
        n_q: int,
        net_arch: list[int],
        n_critics: int = 2,
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.n_agents, self.action_dim = n_agents, action_dim
        in_features = state_dim + n_agents * action_dim + n_agents
        self.q_networks = nn.ModuleList(
            [AgentMLP(n_agents, in_features, net_arch, n_q, shared=shared, layer_norm=True) for _ in range(n_critics)]
        )
        self.register_buffer("eye", th.eye(n_agents), persistent=False)

    def critic_input(self, state: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None) -> th.Tensor:
        """
        :param state: ``(B, D)`` joint state
        :param actions: ``(B, n, A)`` encoded joint action (the teammates' actions for each agent)
        :param own_actions: ``(B, n, A)`` each agent's own action for its own slot, or None (zeros)
        :return: ``(B, n, D + n * A + n)`` one input row per agent
        """
        batch = state.shape[0]
        eye = self.eye.to(actions.dtype)
        per_agent = actions.unsqueeze(1) * (1.0 - eye).unsqueeze(-1)  # (B, i, j, A): teammates j of agent i
        if own_actions is not None:
            per_agent = per_agent + own_actions.unsqueeze(2) * eye.unsqueeze(-1)
        joint = state.unsqueeze(1).expand(batch, self.n_agents, -1)
        ids = self.eye.to(state.dtype).expand(batch, -1, -1)
        return th.cat([joint, per_agent.reshape(batch, self.n_agents, -1).to(state.dtype), ids], dim=-1)

    def forward(self, state: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None = None) -> list[th.Tensor]:
        x = self.critic_input(state, actions, own_actions)
        return [q(x) for q in self.q_networks]


def soft_state_value(
    q_values: th.Tensor, ent_coef: th.Tensor, log_prob: th.Tensor, probs: th.Tensor | None = None
) -> th.Tensor:
    """
    The soft value inside Eq. 4: ``E_a [min_m Q^m(s, a) - alpha_i log pi_i(a | s^i)]``.

    :param q_values: ``(B, n, A)`` min-over-critics Q of every own action (discrete) or ``(B, n)`` of the sampled one
    :param ent_coef: ``(n,)`` temperatures alpha_i
    :param log_prob: ``(B, n, A)`` log-probabilities of every action (discrete) or ``(B, n)`` of the sampled one
    :param probs: ``(B, n, A)`` probabilities (discrete: the expectation is an exact sum), None for continuous
    :return: ``(B, n)``
    """
    if probs is None:
        return q_values - ent_coef * log_prob
    return (probs * (q_values - ent_coef[:, None] * log_prob)).sum(-1)


def soft_td_target(rewards: th.Tensor, terminated: th.Tensor, gamma: float, next_value: th.Tensor) -> th.Tensor:
    """Eq. 4: ``y_i = r^i + gamma (1 - terminated) V_i(s')``; time-limit ends bootstrap. Shapes ``(B, n)``, ``(B,)``."""
    return rewards + (1.0 - terminated).unsqueeze(-1) * gamma * next_value


QFunction = Callable[..., list[th.Tensor]]


def _min_q(q_function: QFunction, *args: Any, **kwargs: Any) -> th.Tensor:
    return th.min(th.stack(q_function(*args, **kwargs)), dim=0).values


@th.no_grad()
def soft_next_value(
    head: ActionHead,
    target_q_function: QFunction,
    next_state: th.Tensor,
    next_sample: ActionSample,
    ent_coef: th.Tensor,
) -> th.Tensor:
    """
    The soft value ``V_i(s')`` inside Eq. 4 from the target critics, without gradient.

    Teammates' next actions are sampled from their current policies (``next_sample``); agent ``i``'s
    own next action is summed over exactly for discrete actions.

    :param head: The action head (discrete or continuous)
    :param target_q_function: ``(state, actions, own_actions=None) -> [Q^m]`` with the target critics
    :param next_state: ``(B, D)`` joint state at t + 1
    :param next_sample: The current policies' action sample at t + 1
    :param ent_coef: ``(n,)`` temperatures
    :return: ``(B, n)``
    """
    if isinstance(head, CategoricalHead):
        next_q = _min_q(target_q_function, next_state, next_sample.encoded)
        assert next_sample.log_probs is not None
        return soft_state_value(next_q, ent_coef, next_sample.log_probs, next_sample.probs)
    next_q = _min_q(target_q_function, next_state, next_sample.action, own_actions=next_sample.action).squeeze(-1)
    return soft_state_value(next_q, ent_coef, next_sample.log_prob)


def soft_critic_loss(
    head: ActionHead,
    q_function: QFunction,
    state: th.Tensor,
    actions: th.Tensor,
    target_q: th.Tensor,
    valid: th.Tensor,
) -> tuple[th.Tensor, th.Tensor]:
    """
    Eq. 3 against the targets of Eq. 4 (``soft_td_target``), averaged over valid transitions and agents.

    :param head: The action head (discrete or continuous)
    :param q_function: ``(state, actions, own_actions=None) -> [Q^m]``, each ``(B, n, n_q)``
    :param state: ``(B, D)`` joint state at t
    :param actions: ``(B, n)`` or ``(B, n, d)`` buffer actions at t
    :param target_q: ``(B, n)`` targets ``y_i`` (not differentiated)
    :param valid: ``(B, n)`` 1 for real transitions (0 where the window crosses a reset)
    :return: ``(loss, mean Q of the first critic)``
    """
    discrete = isinstance(head, CategoricalHead)
    target_q = target_q.detach()
    action_enc = head.encode(actions)
    current_q = q_function(state, action_enc, own_actions=None if discrete else action_enc)
    if discrete:
        current_q = [q.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1) for q in current_q]
    else:
        current_q = [q.squeeze(-1) for q in current_q]
    loss = th.stack([masked_mean(0.5 * (q - target_q) ** 2, valid) for q in current_q]).sum()
    return loss, current_q[0].detach().mean()


def soft_actor_loss(
    head: ActionHead,
    q_function: QFunction,
    state: th.Tensor,
    actions: th.Tensor,
    sample: ActionSample,
    ent_coef: th.Tensor,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    Eq. 2 per agent: minimise ``E_{a^i ~ pi_i}[alpha_i log pi_i(a^i) - min_m Q^m_i(s, a^{-i}, a^i)]``.

    Teammates' actions are the buffer actions. Discrete: exact expectation over agent ``i``'s actions
    (Q is not differentiated). Continuous: reparameterised, the gradient flows through Q to the action
    only (the caller steps the actor optimizer alone).

    :return: ``(per-agent loss (B, n), entropy estimate (B, n), detached min-over-critics Q)``; the Q is
        of every own action ``(B, n, A)`` for discrete actions (``action_gap`` reads it), of the sampled one
        ``(B, n)`` for continuous ones
    """
    action_enc = head.encode(actions)
    if isinstance(head, CategoricalHead):
        with th.no_grad():
            q_pi = _min_q(q_function, state, action_enc)
        assert sample.probs is not None and sample.log_probs is not None
        return -soft_state_value(q_pi, ent_coef, sample.log_probs, sample.probs), sample.entropy(), q_pi
    q_pi = _min_q(q_function, state, action_enc, own_actions=sample.action).squeeze(-1)
    return -soft_state_value(q_pi, ent_coef, sample.log_prob), sample.entropy(), q_pi.detach()


def action_gaps(q_values: th.Tensor) -> th.Tensor:
    """``max_a Q - min_a Q`` over the last (own-action) dimension: ``(..., A) -> (...)``."""
    return q_values.max(dim=-1).values - q_values.min(dim=-1).values


def action_gap(q_values: th.Tensor, weights: th.Tensor) -> float:
    """
    How far the critics rank agent ``i``'s own actions apart: the weighted mean of ``max_a Q - min_a Q``.

    A diagnostic, not a loss: where it stays far below the entropy bonus ``alpha_i log|A|`` the actor
    update (Eq. 2) is all entropy and the policy cannot leave uniform for a reason the task gives.

    :param q_values: ``(B, n, A)`` Q of every own action (``soft_actor_loss``'s third output, discrete actions)
    :param weights: ``(B, n)`` 1 for the states that count (acting agents)
    :return: The mean gap, or NaN for continuous actions (``q_values`` of shape ``(B, n)``)
    """
    if q_values.dim() < 3:
        return float("nan")
    return float(masked_mean(action_gaps(q_values), weights))


def temperature_loss(log_ent_coef: th.Tensor, entropy: th.Tensor, target_entropy: float) -> th.Tensor:
    """Eq. 5 in log-space: raise ``alpha_i`` when agent ``i``'s entropy is below the target."""
    return (log_ent_coef * (entropy.detach() - target_entropy)).mean()


# Fraction of the maximum entropy log|A| used as the discrete target entropy (CleanRL's SAC-discrete value;
# the 0.98 of Christodoulou 2019 keeps policies close to uniform for very long).
DISCRETE_TARGET_ENTROPY_SCALE = 0.89


def resolve_target_entropy(
    head: ActionHead, target_entropy: str | float, discrete_scale: float = DISCRETE_TARGET_ENTROPY_SCALE
) -> float:
    """``"auto"``: ``discrete_scale * log|A|`` (default 0.89) for discrete actions, ``-act_dim`` for continuous ones."""
    if target_entropy != "auto":
        return float(target_entropy)
    if isinstance(head, CategoricalHead):
        return discrete_scale * float(np.log(head.n_actions))
    return -float(head.act_dim)


def make_temperatures(
    ent_coef: str | float, n_agents: int, device: th.device, learning_rate: float
) -> tuple[th.Tensor, th.optim.Optimizer | None]:
    """
    One temperature ``alpha_i`` per agent (Eq. 5), as ``log alpha`` (SB3's parameterisation).

    :param ent_coef: ``"auto"`` (learned from 1), ``"auto_<v>"`` (learned from v) or a fixed float
    :return: ``(log_ent_coef (n,), its optimizer or None when fixed)``
    """
    if isinstance(ent_coef, str):
        # SB3 reads any string that starts with "auto" as "auto" ("autox" included); refuse what it cannot mean.
        init = ent_coef[len("auto_") :] if ent_coef.startswith("auto_") else ""
        try:
            init_value = 1.0 if ent_coef == "auto" else float(init)
        except ValueError:
            message = f"ent_coef must be 'auto', 'auto_<init>' (e.g. 'auto_0.1') or a float, got {ent_coef!r}."
            raise ValueError(message) from None
        if init_value <= 0:
            raise ValueError(f"The initial value of ent_coef must be > 0, got {init_value}.")
        log_ent_coef = th.full((n_agents,), float(np.log(init_value)), device=device).requires_grad_(True)
        return log_ent_coef, th.optim.Adam([log_ent_coef], lr=learning_rate)
    if ent_coef <= 0:
        raise ValueError(f"A fixed ent_coef must be > 0, got {ent_coef}.")
    return th.full((n_agents,), float(np.log(ent_coef)), device=device), None
