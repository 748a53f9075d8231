"""
MAMBA's imagination and its PPO losses (Egorov & Shpilman 2022, Sec. 4.2; the reference's ``actor_rollout``,
``critic_rollout`` and ``actor_loss``).

From posterior states ``(h^i_t, z^i_t)`` every agent acts with its own actor on its own features ``[h^i, z^i]``,
and the world model's transition (with the agents' attention) imagines the next states from the joint action for
``H`` steps. At each step the reward and continuation heads read ``[h^i_{tau+1}, z^i_tau]``; as in the reference,
every agent's imagined reward is the mean of the agents' predicted rewards (the team reward), while the
continuation is each agent's own. The attention critic gives the values of the imagined states, and the
lambda-returns (``clwpo/lambda_return.py``, DreamerV1 Eq. 6) of the ``H`` steps are the targets.

Unlike Dreamer, the actors are not trained through the model: the trajectories are data (all of imagination runs
without gradient), and the actors are updated by PPO's clipped surrogate (Schulman et al. 2017, Eq. 7) on them,
with the imagination pass's log-probabilities as the old policy, for several epochs of minibatches, plus an
entropy bonus; the critic regresses onto the returns in the same minibatches.
"""

from typing import TYPE_CHECKING, NamedTuple

import torch as th

from sb3_clwpo.clwpo.lambda_return import lambda_returns
from sb3_clwpo.common.masking import masked_mean
from sb3_clwpo.mamba.world_model import RSSMState
from sb3_clwpo.mappo.losses import clipped_surrogate_loss, clipped_value_loss

if TYPE_CHECKING:
    from sb3_clwpo.mamba.policies import MAMBAPolicy


class ImaginedTrajectories(NamedTuple):
    """``H`` imagined steps from ``N`` starts, what PPO trains on (all detached)."""

    features: th.Tensor  # (H, N, n, F) the features each action was taken from
    actions: th.Tensor  # (H, N, n) int64
    old_log_probs: th.Tensor  # (H, N, n) log-probabilities of the actions under the imagining policy
    returns: th.Tensor  # (H, N, n) lambda-returns
    values: th.Tensor  # (H, N, n) the critic's values of the states the actions were taken from
    rewards: th.Tensor  # (H, N, n) imagined team rewards
    mask: th.Tensor  # (H, N, n) 1 for the agents that act at the start (0 for those that have left the episode)


def imagine(
    policy: "MAMBAPolicy", start: RSSMState, horizon: int, gamma: float, lam: float, active: th.Tensor | None = None
) -> ImaginedTrajectories:
    """
    Roll out the agents' actors in the world model from ``start`` (no gradient anywhere).

    :param policy: The MAMBA policy (world model, actors, critic)
    :param start: ``(N, n, H)`` GRU states and ``(N, n, K * C)`` latents to start from
    :param horizon: Imagined steps ``H``
    :param gamma: Discount factor
    :param lam: Lambda of the lambda-returns
    :param active: ``(N, n)`` 1 for the agents that act at the start (default: all); the others' steps are masked
    """
    world_model, n = policy.world_model, policy.n_agents
    state = RSSMState(start.hidden.detach().float(), start.latent.detach().float())
    features, actions, log_probs, rewards, continues = [], [], [], [], []
    with th.no_grad():
        for _ in range(horizon):
            features.append(world_model.features(*state))
            sample = policy.act(features[-1])
            with policy.autocast():
                next_hidden = world_model.recur(state, sample.encoded).float()
                transition_features = world_model.reward_features(next_hidden, state.latent)
                reward = world_model.predict_reward(transition_features)
                cont = th.sigmoid(world_model.continuation_logits(transition_features))
                next_latent = world_model.prior(next_hidden).sample.float()
            actions.append(sample.action)
            log_probs.append(sample.log_prob)
            rewards.append(reward.mean(-1, keepdim=True).expand(-1, n))  # the team reward, as the reference
            continues.append(cont)
            state = RSSMState(next_hidden, next_latent)
        features.append(world_model.features(*state))
        all_features = th.stack(features)  # (H + 1, N, n, F)
        values = policy.values(all_features)
        returns, _ = lambda_returns(th.stack(rewards), values, th.stack(continues), gamma, lam)
    mask = (th.ones_like(returns[0]) if active is None else active.float()).expand_as(returns)
    return ImaginedTrajectories(
        all_features[:-1], th.stack(actions), th.stack(log_probs), returns, values[:-1], th.stack(rewards), mask
    )


class PPOLoss(NamedTuple):
    """The actor loss on one minibatch and its diagnostics."""

    loss: th.Tensor
    surrogate: th.Tensor  # mean clipped surrogate loss
    entropy: th.Tensor  # mean policy entropy
    clip_fraction: th.Tensor  # fraction of ratios outside [1 - eps, 1 + eps]
    approx_kl: th.Tensor  # mean (rho - 1) - log rho (Schulman's estimator of KL(old || new))


def ppo_actor_loss(
    logits: th.Tensor,
    actions: th.Tensor,
    old_log_probs: th.Tensor,
    advantages: th.Tensor,
    clip_range: float = 0.2,
    ent_coef: float = 1e-3,
    mask: th.Tensor | None = None,
) -> PPOLoss:
    """
    The reference's actor loss: PPO's clipped surrogate (Schulman et al. 2017, Eq. 7, MAPPO's
    ``clipped_surrogate_loss``) minus ``ent_coef`` times the entropy, averaged over samples.

    :param logits: ``(..., A)`` the current actors' logits on the imagined features
    :param actions: ``(...)`` the imagined actions
    :param old_log_probs: ``(...)`` their log-probabilities at imagination
    :param advantages: ``(...)`` their advantages (detached)
    :param clip_range: PPO's ``eps``
    :param ent_coef: Weight of the entropy bonus
    :param mask: ``(...)`` 1 for the samples that count (default: all)
    """
    all_log_probs = th.log_softmax(logits.float(), dim=-1)
    log_prob = all_log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
    mask = th.ones_like(log_prob) if mask is None else mask
    surrogate, ratio = clipped_surrogate_loss(log_prob, old_log_probs.detach(), advantages.detach(), clip_range, mask)
    entropy = masked_mean(-(all_log_probs.exp() * all_log_probs).sum(-1), mask)
    with th.no_grad():
        clip_fraction = masked_mean(((ratio - 1.0).abs() > clip_range).float(), mask)
        approx_kl = masked_mean((ratio - 1.0) - ratio.log(), mask)
    return PPOLoss(surrogate - ent_coef * entropy, surrogate, entropy, clip_fraction, approx_kl)


def value_loss(values: th.Tensor, returns: th.Tensor, mask: th.Tensor | None = None) -> th.Tensor:
    """The critic's regression onto the (detached) lambda-returns: ``mean((V - G)^2 / 2)``, as the reference."""
    values = values.float()
    mask = th.ones_like(values) if mask is None else mask
    # MAPPO's value loss without clipping or Huber is exactly this masked half squared error.
    return clipped_value_loss(values, values.detach(), returns.detach(), None, None, mask)
