"""
Adaptive self-imagination in the latent world (paper Eq. 11-12, Appendix C's process).

From each posterior state of the batch (the global latent ``s_t``, and every agent's GRU state ``h^j_t``,
local-latent mean ``s^j_t`` and encoder output ``e^j_t``), every agent ``i`` imagines its own trajectory of
``h_i`` steps. At each step every agent's features are ``f^j = [h^j, s^j, e^j]``, with ``e^j`` from the
embedding head after the first step; agent ``i`` acts with its own actor on ``f^i`` and its
teammate models predict the others' actions from ``f^j``; the transition gives the next global latent,
the VAE decoder the next local latents ``s^j``, the GRU (f2) the next ``h^j`` from ``[s^j, a^j]``, the
reward head agent ``i``'s reward and the continuation head the probability that the episode goes on. The
``n`` trajectories of one start run as one batch, so imagination costs one network call per step for all
agents; each trajectory steps the whole team, so a team of more than ``n_imagined`` agents imagines the
trajectories of ``n_imagined`` agents drawn at random per start (``imagined_agents``), which keeps the cost
linear in the team.

The actor of agent ``i`` is trained by the analytic gradient of its lambda-returns through the model, as the
paper says (straight-through one-hot samples for discrete actions, reparameterised ones for continuous
actions), with the returns divided by the percentile scale ``S`` of ``return_normalization.py`` (DreamerV3;
not in the paper). REINFORCE with a value baseline, DreamerV2's estimator for discrete actions, measured no
gain on pistonball_5 (docs/experiments.md) and is not offered. Only the actor is updated by this loss: the
world model, teammate models and values are frozen here.
"""

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING, NamedTuple

import torch as th
from torch import nn

from sb3_clwpo.clwpo.lambda_return import lambda_returns

if TYPE_CHECKING:
    from sb3_clwpo.clwpo.policies import CLWPOPolicy


class ImaginationStart(NamedTuple):
    """The posterior states imagination starts from (detached inside ``imagine``)."""

    global_latent: th.Tensor  # (N, G) noise-free s_t
    hidden: th.Tensor  # (N, n, H) every agent's GRU state h^j_t
    local: th.Tensor  # (N, n, Z) every agent's local-latent mean s^j_t
    embed: th.Tensor  # (N, n, E) every agent's encoder output e^j_t


class Imagination(NamedTuple):
    """
    Imagined trajectories and the quantities the actor and value losses need.

    Trajectory ``k`` of start ``b`` is agent ``agents[b, k]``'s own: ``m = n`` trajectories per start (every agent,
    ``agents[b] = 0..n-1``) or a random subset of ``m < n`` agents per start (``imagine``'s ``n_imagined``).
    """

    features: th.Tensor  # (H + 1, N, m, n, F): every agent's features along each trajectory, detached
    returns: th.Tensor  # (H, N, m): V_lambda(s_tau) of the trajectory's agent (0 beyond its h_i), differentiable
    mask: th.Tensor  # (H, N, m): 1 for tau < h_i
    weights: th.Tensor  # (H, N, m): probability that the trajectory is still alive at tau (detached)
    entropy: th.Tensor  # (H, N, m): entropy of the trajectory's agent's own action at tau
    agents: th.Tensor  # (N, m) long: whose trajectory each one is


@contextlib.contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Temporarily stop gradients to ``modules``' parameters (they still pass gradients to their inputs)."""
    params = [p for module in modules for p in module.parameters() if p.requires_grad]
    for param in params:
        param.requires_grad_(False)
    try:
        yield
    finally:
        for param in params:
            param.requires_grad_(True)


def imagined_agents(n_starts: int, n_agents: int, n_imagined: int | None, device: th.device) -> th.Tensor:
    """
    Whose trajectories ``imagine`` rolls out from each start: ``(N, m)`` agent indices.

    Every agent (``0..n-1`` in order) when ``n_imagined`` is None or at least ``n``; otherwise ``n_imagined``
    distinct agents drawn at random for each start. One trajectory steps the whole team, so ``n`` trajectories per
    start cost ``n^2``; a fixed ``m`` keeps imagination linear in the team while every agent's actor still learns
    from ``m / n`` of the starts.
    """
    if n_imagined is None or n_imagined >= n_agents:
        return th.arange(n_agents, device=device).expand(n_starts, -1)
    return th.rand(n_starts, n_agents, device=device).argsort(dim=1)[:, :n_imagined]


def own_entries(x: th.Tensor, agents: th.Tensor) -> th.Tensor:
    """``(..., N, m, n) -> (..., N, m)``: the entry of each trajectory's own agent ``agents[b, k]``."""
    return x.gather(-1, agents.expand(*x.shape[:-1]).unsqueeze(-1)).squeeze(-1)


def imagine(
    policy: "CLWPOPolicy",
    start: ImaginationStart,
    horizons: th.Tensor,
    gamma: float,
    lam: float,
    agents: th.Tensor | None = None,
) -> Imagination:
    """
    Roll out the agents' imagination from ``start`` (Eq. 11's ``E_{p_theta, pi_i}``).

    :param policy: The CLWPO policy (world model, actors, teammate models, value targets)
    :param start: The posterior states to start from
    :param horizons: ``(n,)`` rollout length ``h_i`` of each agent (Eq. 10)
    :param gamma: Discount factor
    :param lam: Lambda of the lambda-returns
    :param agents: ``(N, m)`` whose own trajectory to imagine from each start (``imagined_agents``); None: every agent's
    """
    n, head, representation = policy.n_agents, policy.head, policy.representation
    n_starts = start.global_latent.shape[0]
    every_agent = agents is None
    if agents is None:
        agents = imagined_agents(n_starts, n, None, start.global_latent.device)
    n_self = agents.shape[1]
    max_h = int(horizons.max())
    own_mask = th.nn.functional.one_hot(agents, n).float().unsqueeze(-1)  # (N, m, n, 1): the trajectory's own agent
    mate_mask = 1.0 - own_mask

    def per_trajectory(x: th.Tensor) -> th.Tensor:
        # (N, ...) -> (N, m, ...): the same start for each imagined trajectory.
        return x.detach().float().unsqueeze(1).expand(-1, n_self, *x.shape[1:])

    state, hidden, local, embed = (per_trajectory(x) for x in start)
    features = [representation.features(hidden, local, embed)]  # each (N, m, n, F)
    rewards, continues, entropies = [], [], []
    with frozen(policy.representation, policy.world, policy.teammates, policy.value_target):
        for _ in range(max_h):
            if every_agent:
                # Trajectory i needs only agent i's actor on its own features f^i: the diagonal.
                own = policy.act(features[-1].diagonal(dim1=1, dim2=2).movedim(-1, 1))  # (N, n, ...)
                own_action, own_entropy = own.encoded.unsqueeze(2), own.entropy()
            else:
                # The actors' weights are per agent, so each runs on its own features of every trajectory; only the
                # trajectory's own agent acts with it, and its action alone carries gradient.
                own = policy.act(features[-1])  # (N, m, n, ...)
                own_action, own_entropy = own.encoded, own_entries(own.entropy(), agents)
            # Row k of the features is what its agent imagines, so that agent's model of j reads f^j of trajectory k.
            mates = head.sample(policy.teammate_params(features[-1]))
            joint = own_mask * own_action + mate_mask * mates.encoded  # (N, m, n, A)
            with policy.autocast():
                next_hidden = representation.recur(hidden, local, joint).float()
                state = policy.world.step(state, joint).float()
                reward = policy.world.predict_reward(state)
                cont = th.sigmoid(policy.world.continuation(state).float()).squeeze(-1)
                local = representation.decode_local(state).float()  # (N, m, n, Z)
                embed = representation.predict_embed(next_hidden, local).float()
            hidden = next_hidden
            features.append(representation.features(hidden, local, embed))
            rewards.append(own_entries(reward, agents))  # the own agent's reward in its trajectory
            continues.append(cont)
            entropies.append(own_entropy)
        all_features = th.stack(features)  # (H + 1, N, m, n, F)
        # Frozen, but not without gradient: v(s_h) bootstraps the returns the actor is trained through.
        with policy.autocast():
            values = own_entries(policy.value_target(all_features.flatten(-2)).float(), agents)  # (H + 1, N, m)
    cont_stack = th.stack(continues)
    returns, mask = lambda_returns(th.stack(rewards), values, cont_stack, gamma, lam, horizons[agents])
    # Weight step tau by the probability that the imagined episode has not ended before it (Dreamer).
    alive = th.cat([th.ones_like(cont_stack[:1]), th.cumprod(cont_stack[:-1], dim=0)]).detach()
    return Imagination(all_features.detach(), returns, mask, alive, th.stack(entropies), agents)


def imagination_entropy_weight(ent_coef: th.Tensor, model_free_weight: float) -> th.Tensor:
    """
    The entropy weight of the imagination actor loss: ``alpha_i * max(0, 1 - model_free_weight)``.

    The MASAC term of the HPO loss already carries ``model_free_weight * alpha_i`` of entropy bonus, so the
    actor's entropy weight is ``alpha_i`` in total (what Eq. 5 tunes) for every ``model_free_weight <= 1``:
    all of it from MASAC at the default weight 1, all of it from imagination for CLWPO-image (weight 0).
    """
    return ent_coef * max(0.0, 1.0 - model_free_weight)


def imagination_actor_loss(imagination: Imagination, ent_coef: th.Tensor, return_scale: float = 1.0) -> th.Tensor:
    """
    Eq. 11 as a loss: ``-sum_tau V_lambda(s_tau) / S`` of each agent over its ``h_i`` steps, plus its entropy bonus.

    :param imagination: ``imagine``'s output
    :param ent_coef: ``(n,)`` entropy weight of each agent's actor
    :param return_scale: The divisor ``S >= 1`` of the returns (``ReturnNormalizer.scale``)
    """
    weights = imagination.weights * imagination.mask
    objective = imagination.returns / return_scale + ent_coef[imagination.agents] * imagination.entropy
    return -(weights * objective).sum() / imagination.mask.sum().clamp(min=1.0)


def imagination_value_loss(policy: "CLWPOPolicy", imagination: Imagination) -> th.Tensor:
    """Eq. 12: regress ``v_psi_i`` (on all agents' features) on the detached lambda-returns of agent ``i``'s ``h_i`` steps."""
    with policy.autocast():
        values = policy.value(imagination.features[:-1].flatten(-2)).float()  # (H, N, m, n)
    values = own_entries(values, imagination.agents)
    weights = imagination.weights * imagination.mask
    return (0.5 * weights * (values - imagination.returns.detach()) ** 2).sum() / imagination.mask.sum().clamp(min=1.0)
