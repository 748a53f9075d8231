"""
Adaptive self-imagination in the latent world (paper Eq. 11-12, Appendix C's process).

From each posterior state of the batch (the global latent ``s_t``, and every agent's GRU state ``h^j_t``,
local-latent mean ``s^j_t`` and encoder output ``e^j_t``), every agent ``i`` imagines its own trajectory of
``h_i`` steps. At each step every agent's features are ``f^j = [h^j, s^j, e^j]``, with ``e^j`` from the
embedding head after the first step; agent ``i`` acts with its own actor on ``f^i`` and its
teammate models predict the others' actions from ``f^j``; the transition gives the next global latent,
the VAE decoder the next local latents ``s^j``, the GRU (f2) the next ``h^j`` from ``[s^j, a^j]``, the
reward head agent ``i``'s reward and the continuation head the probability that the episode goes on. The
``n`` trajectories of one start run as one batch (axis ``self``), so imagination costs one network call
per step for all agents.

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
    """Imagined trajectories of every agent and the quantities the actor and value losses need."""

    features: th.Tensor  # (H + 1, N, n_self, n, F): every agent's features along agent i's trajectory, detached
    returns: th.Tensor  # (H, N, n): V_lambda(s_tau) of agent i (0 beyond h_i), differentiable in the actor
    mask: th.Tensor  # (H, N, n): 1 for tau < h_i
    weights: th.Tensor  # (H, N, n): probability that the trajectory is still alive at tau (detached)
    entropy: th.Tensor  # (H, N, n): entropy of agent i's own action at tau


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


def imagine(
    policy: "CLWPOPolicy",
    start: ImaginationStart,
    horizons: th.Tensor,
    gamma: float,
    lam: float,
) -> Imagination:
    """
    Roll out every agent's imagination from ``start`` (Eq. 11's ``E_{p_theta, pi_i}``).

    :param policy: The CLWPO policy (world model, actors, teammate models, value targets)
    :param start: The posterior states to start from
    :param horizons: ``(n,)`` rollout length ``h_i`` of each agent (Eq. 10)
    :param gamma: Discount factor
    :param lam: Lambda of the lambda-returns
    """
    n, head, representation = policy.n_agents, policy.head, policy.representation
    max_h = int(horizons.max())
    eye = th.eye(n, device=start.global_latent.device)
    own_mask, mate_mask = eye.unsqueeze(-1), (1.0 - eye).unsqueeze(-1)

    def per_trajectory(x: th.Tensor) -> th.Tensor:
        # (N, ...) -> (N, self, ...): the same start for each agent's own trajectory.
        return x.detach().float().unsqueeze(1).expand(-1, n, *x.shape[1:])

    state, hidden, local, embed = (per_trajectory(x) for x in start)
    features = [representation.features(hidden, local, embed)]  # each (N, self, n, F)
    rewards, continues, entropies = [], [], []
    with frozen(policy.representation, policy.world, policy.teammates, policy.value_target):
        for _ in range(max_h):
            # Trajectory i needs only agent i's actor on its own features f^i: the diagonal.
            own_input = features[-1].diagonal(dim1=1, dim2=2).movedim(-1, 1)  # (N, n, F)
            own = policy.act(own_input)
            # Row i of the features is what agent i imagines, so agent i's model of j reads f^j of trajectory i.
            mates = head.sample(policy.teammate_params(features[-1]))
            joint = own_mask * own.encoded.unsqueeze(2) + mate_mask * mates.encoded  # (N, self, n, A)
            with policy.autocast():
                next_hidden = representation.recur(hidden, local, joint).float()
                state = policy.world.step(state, joint).float()
                reward = policy.world.predict_reward(state)
                cont = th.sigmoid(policy.world.continuation(state).float()).squeeze(-1)
                local = representation.decode_local(state).float()  # (N, self, n, Z)
                embed = representation.predict_embed(next_hidden, local).float()
            hidden = next_hidden
            features.append(representation.features(hidden, local, embed))
            rewards.append(reward.diagonal(dim1=-2, dim2=-1))  # agent i's reward in its own trajectory
            continues.append(cont)
            entropies.append(own.entropy())
        all_features = th.stack(features)  # (H + 1, N, self, n, F)
        # Frozen, but not without gradient: v(s_h) bootstraps the returns the actor is trained through.
        with policy.autocast():
            values = policy.value_target(all_features.flatten(-2)).float().diagonal(dim1=-2, dim2=-1)  # (H + 1, N, n)
    cont_stack = th.stack(continues)
    returns, mask = lambda_returns(th.stack(rewards), values, cont_stack, gamma, lam, horizons)
    # Weight step tau by the probability that the imagined episode has not ended before it (Dreamer).
    alive = th.cat([th.ones_like(cont_stack[:1]), th.cumprod(cont_stack[:-1], dim=0)]).detach()
    return Imagination(all_features.detach(), returns, mask, alive, th.stack(entropies))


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
    objective = imagination.returns / return_scale + ent_coef * imagination.entropy
    return -(weights * objective).sum() / imagination.mask.sum().clamp(min=1.0)


def imagination_value_loss(policy: "CLWPOPolicy", imagination: Imagination) -> th.Tensor:
    """Eq. 12: regress ``v_psi_i`` (on all agents' features) on the detached lambda-returns of agent ``i``'s ``h_i`` steps."""
    with policy.autocast():
        values = policy.value(imagination.features[:-1].flatten(-2)).float().diagonal(dim1=-2, dim2=-1)
    weights = imagination.weights * imagination.mask
    return (0.5 * weights * (values - imagination.returns.detach()) ** 2).sum() / imagination.mask.sum().clamp(min=1.0)
