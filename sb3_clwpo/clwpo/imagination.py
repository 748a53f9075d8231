"""
Adaptive self-imagination in the latent world (paper Eq. 11-12, Appendix C's process).

From each posterior global latent ``s_t`` of the batch, every agent ``i`` imagines its own trajectory of
``h_i`` steps: at each step the VAE decoder gives the local latents ``s^j``, agent ``i`` acts with its
own actor on ``s^i`` and its teammate models predict the others' actions from ``s^j``; the transition
gives the next global latent, the reward head agent ``i``'s reward and the continuation head the
probability that the episode goes on. The ``n`` trajectories of one start run as one batch
(axis ``self``), so imagination costs one network call per step for all agents.

The actor of agent ``i`` is trained by the analytic gradient of its lambda-returns through the model
(straight-through one-hot samples for discrete actions, reparameterised ones for continuous actions);
only the actor is updated by this loss: the world model, teammate models and values are frozen here.
"""

import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING, NamedTuple

import torch as th
from torch import nn

from sb3_clwpo.clwpo.lambda_return import lambda_returns
from sb3_clwpo.common.distributions import CategoricalHead

if TYPE_CHECKING:
    from sb3_clwpo.clwpo.policies import CLWPOPolicy


class Imagination(NamedTuple):
    """Imagined trajectories of every agent and the quantities the actor and value losses need."""

    states: th.Tensor  # (H + 1, N, n, G): s_tau of agent i's trajectory, detached
    returns: th.Tensor  # (H, N, n): V_lambda(s_tau) of agent i (0 beyond h_i)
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


def imagine(policy: "CLWPOPolicy", start: th.Tensor, horizons: th.Tensor, gamma: float, lam: float) -> Imagination:
    """
    Roll out every agent's imagination from ``start`` (Eq. 11's ``E_{p_theta, pi_i}``).

    :param policy: The CLWPO policy (world model, actors, teammate models, value targets)
    :param start: ``(N, G)`` posterior global latents (detached inside)
    :param horizons: ``(n,)`` rollout length ``h_i`` of each agent (Eq. 10)
    :param gamma: Discount factor
    :param lam: Lambda of the lambda-returns
    """
    n, head = policy.n_agents, policy.head
    max_h = int(horizons.max())
    eye = th.eye(n, device=start.device)
    own_mask, mate_mask = eye.unsqueeze(-1), (1.0 - eye).unsqueeze(-1)
    state = start.detach().unsqueeze(1).expand(-1, n, -1)  # (N, self, G)
    states, rewards, continues, entropies = [state], [], [], []
    with frozen(policy.representation, policy.world, policy.teammates, policy.value_target):
        for _ in range(max_h):
            with policy.autocast():
                local = policy.representation.decode_local(state).float()  # (N, self, n, Z)
            # Trajectory i only needs agent i's actor on its own decoded latent s^i: the diagonal.
            own = policy.act(local.diagonal(dim1=1, dim2=2).movedim(-1, 1))  # (N, n)
            # Row i of `local` is what agent i imagines, so agent i's model of j reads s^j of trajectory i.
            mates = head.sample(policy.teammate_params(local))
            joint = own_mask * own.encoded.unsqueeze(2) + mate_mask * mates.encoded  # (N, self, n, A)
            with policy.autocast():
                state = policy.world.step(state, joint).float()
                reward = policy.world.predict_reward(state)
                cont = th.sigmoid(policy.world.continuation(state).float()).squeeze(-1)
            states.append(state)
            rewards.append(reward.diagonal(dim1=-2, dim2=-1))  # agent i's reward in its own trajectory
            continues.append(cont)
            if isinstance(head, CategoricalHead):
                assert own.probs is not None and own.log_probs is not None
                entropies.append(-(own.probs * own.log_probs).sum(-1))
            else:
                entropies.append(-own.log_prob)
        all_states = th.stack(states)  # (H + 1, N, self, G)
        with policy.autocast():
            values = policy.value_target(all_states).float().diagonal(dim1=-2, dim2=-1)  # (H + 1, N, n)
    cont_stack = th.stack(continues)
    returns, mask = lambda_returns(th.stack(rewards), values, cont_stack, gamma, lam, horizons)
    # Weight step tau by the probability that the imagined episode has not ended before it (Dreamer).
    alive = th.cat([th.ones_like(cont_stack[:1]), th.cumprod(cont_stack[:-1], dim=0)]).detach()
    return Imagination(all_states.detach(), returns, mask, alive, th.stack(entropies))


def imagination_entropy_weight(ent_coef: th.Tensor, model_free_weight: float) -> th.Tensor:
    """
    The entropy weight of the imagination actor loss: ``alpha_i * max(0, 1 - model_free_weight)``.

    The MASAC term of the HPO loss already carries ``model_free_weight * alpha_i`` of entropy bonus, so the
    actor's entropy weight is ``alpha_i`` in total (what Eq. 5 tunes) for every ``model_free_weight <= 1``:
    all of it from MASAC at the default weight 1, all of it from imagination for CLWPO-image (weight 0).
    """
    return ent_coef * max(0.0, 1.0 - model_free_weight)


def imagination_actor_loss(imagination: Imagination, ent_coef: th.Tensor) -> th.Tensor:
    """Eq. 11 as a loss: ``-sum_tau V_lambda(s_tau)`` of each agent over its ``h_i`` steps, plus its entropy bonus."""
    weights = imagination.weights * imagination.mask
    objective = imagination.returns + ent_coef * imagination.entropy
    return -(weights * objective).sum() / imagination.mask.sum().clamp(min=1.0)


def imagination_value_loss(policy: "CLWPOPolicy", imagination: Imagination) -> th.Tensor:
    """Eq. 12: regress ``v_psi_i(s_tau)`` on the (detached) lambda-returns over agent ``i``'s ``h_i`` steps."""
    with policy.autocast():
        values = policy.value(imagination.states[:-1]).float().diagonal(dim1=-2, dim2=-1)
    weights = imagination.weights * imagination.mask
    return (0.5 * weights * (values - imagination.returns.detach()) ** 2).sum() / imagination.mask.sum().clamp(min=1.0)
