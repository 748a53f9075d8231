"""
Teammate models (paper Eq. 8-9): agent ``i``'s models ``pi_hat_{i->j}(a^j | f^j)`` of every teammate ``j != i``.

They read what teammate ``j``'s actor reads, its features ``f^j = [h^j, s^j, e^j]`` (the paper: its local latent
``s^j``), and are trained on detached features and the actions in the buffer: cross-entropy for discrete
actions (Eq. 8), smooth-L1 on the tanh-squashed mean for continuous ones (Eq. 9). Their prediction
errors ``eps_ij`` against the teammates' *current* policies (total variation, or Huber for continuous
actions) set the adaptive rollout length of Eq. 10.

All agents share one model of each teammate: the paper's ``n - 1`` models of ``j`` would all be trained on the same
``(f^j, a^j)`` with the same loss, so they would differ only in their initialisation, at ``n`` times the cost.
"""

from typing import TYPE_CHECKING

import torch as th
import torch.nn.functional as F

from sb3_clwpo.clwpo.adaptive_horizon import continuous_teammate_error, discrete_teammate_error
from sb3_clwpo.common.distributions import CategoricalHead
from sb3_clwpo.common.masking import masked_mean

if TYPE_CHECKING:
    from sb3_clwpo.clwpo.policies import CLWPOPolicy


def teammate_loss(
    policy: "CLWPOPolicy", features: th.Tensor, actions: th.Tensor, valid: th.Tensor
) -> tuple[th.Tensor, th.Tensor]:
    """
    Eq. 8 / Eq. 9 averaged over valid rows and the ``n (n - 1)`` (agent, teammate) pairs.

    The model of teammate ``j`` is the same for every agent ``i != j`` (``CLWPOPolicy.teammates``), so pair ``(i, j)``'s
    loss is teammate ``j``'s, and ``j`` counts once for each valid agent that models it.

    :param policy: The CLWPO policy
    :param features: ``(N, n, F)`` every agent's features ``f^j_t`` (detached here)
    :param actions: ``(N, n)`` or ``(N, n, d)`` the actions ``a^j_t`` taken there
    :param valid: ``(N, n)`` 1 where agent ``j``'s action belongs to ``features``' step (not across a reset, and
        ``j`` has not left); a pair ``(i, j)`` counts where both are valid
    :return: ``(loss, the models' outputs (N, n_j, k), detached)``
    """
    params = policy.teammate_params(features.detach())
    if isinstance(policy.head, CategoricalHead):
        per_mate = -F.log_softmax(params, dim=-1).gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
    else:
        predicted = th.tanh(params[..., : policy.head.action_dim])
        per_mate = F.smooth_l1_loss(predicted, actions.float().view_as(predicted), reduction="none").sum(-1)
    # Teammate j's weight is the number of valid pairs (i, j), i != j: the valid agents other than j.
    modellers = valid * (valid.sum(-1, keepdim=True) - valid)
    return masked_mean(per_mate, modellers), params.detach()


def teammate_errors(policy: "CLWPOPolicy", features: th.Tensor, model_params: th.Tensor) -> th.Tensor:
    """``eps_ij``: how far agent i's model of j is from j's current policy on these features, ``(n, n)``."""
    with th.no_grad():
        policy_params = policy.actor_params(features.detach()).float()
        # Every agent's model of j is the same network, so row i of the (i, j) matrix repeats the per-teammate errors.
        model_params = model_params.unsqueeze(1).expand(-1, policy.n_agents, -1, -1)
        if isinstance(policy.head, CategoricalHead):
            return discrete_teammate_error(F.softmax(policy_params, -1), F.softmax(model_params, -1))
        dim = policy.head.action_dim
        return continuous_teammate_error(th.tanh(policy_params[..., :dim]), th.tanh(model_params[..., :dim]))
