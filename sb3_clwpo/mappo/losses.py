"""
MAPPO's loss terms (Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games", Eq. 1-2).

Each takes per-agent tensors ``(B, n)`` and an ``active`` mask of the same shape, and averages over the agents that
act (agents that have left the episode do not count), as the reference implementation's active masks.
"""

import torch as th
import torch.nn.functional as F

from sb3_clwpo.common.masking import masked_mean
from sb3_clwpo.mappo.buffers import MultiAgentRolloutSamples
from sb3_clwpo.mappo.policies import MAPPOPolicy


def clipped_surrogate_loss(
    log_prob: th.Tensor, old_log_prob: th.Tensor, advantages: th.Tensor, clip_range: float, mask: th.Tensor
) -> tuple[th.Tensor, th.Tensor]:
    """
    PPO's clipped surrogate (Schulman et al. 2017, Eq. 7; MAPPO paper Eq. 1), as a loss to minimise.

    :return: ``(-mean(min(r A, clip(r, 1 - eps, 1 + eps) A)), r)`` with ``r = exp(log_prob - old_log_prob)``
    """
    ratio = th.exp(log_prob - old_log_prob)
    surrogate = th.min(ratio * advantages, ratio.clamp(1.0 - clip_range, 1.0 + clip_range) * advantages)
    return -masked_mean(surrogate, mask), ratio


def clipped_value_loss(
    values: th.Tensor,
    old_values: th.Tensor,
    targets: th.Tensor,
    clip_range_vf: float | None,
    huber_delta: float | None,
    mask: th.Tensor,
) -> th.Tensor:
    """
    MAPPO's value loss (paper Eq. 2; all in the value network's normalised scale).

    The error is scored by a Huber loss with ``huber_delta`` (the reference's default, 10) or, with None, by
    ``0.5 e^2``. With ``clip_range_vf``, the loss is ``max(l(R - V), l(R - V_clip))`` where
    ``V_clip = V_old + clip(V - V_old, -eps, eps)`` (PPO2's pessimistic value clipping, as the reference).
    """

    def score(error: th.Tensor) -> th.Tensor:
        if huber_delta is None:
            return 0.5 * error**2
        return F.huber_loss(error, th.zeros_like(error), reduction="none", delta=huber_delta)

    loss = score(targets - values)
    if clip_range_vf is not None:
        clipped = old_values + (values - old_values).clamp(-clip_range_vf, clip_range_vf)
        loss = th.max(loss, score(targets - clipped))
    return masked_mean(loss, mask)


def minibatch_losses(
    policy: MAPPOPolicy,
    batch: MultiAgentRolloutSamples,
    clip_range: float,
    clip_range_vf: float | None,
    advantage_stats: tuple[float, float],
    normalize_value: bool,
    huber_delta: float | None,
    ent_coef: float,
    vf_coef: float,
) -> dict[str, th.Tensor]:
    """
    MAPPO's loss terms on one minibatch of joint steps; ``loss`` is their weighted sum, the rest are for logging.

    :param policy: The MAPPO policy (its actor gives the log-probabilities and entropies, its value the values)
    :param batch: Joint steps from ``MultiAgentRolloutBuffer.get``
    :param clip_range: Clipping of the probability ratio
    :param clip_range_vf: Clipping of the value change (normalised scale), or None
    :param advantage_stats: Mean and standard deviation the advantages are standardised with (the whole rollout's)
    :param normalize_value: Whether the value network regresses normalised returns (``policy.value_norm``)
    :param huber_delta: Huber threshold of the value error, or None for the squared error
    :param ent_coef: Entropy bonus coefficient
    :param vf_coef: Value loss coefficient
    """
    values, log_prob, entropy = policy.evaluate_actions(batch.observations, batch.actions)
    mean, std = advantage_stats
    advantages = (batch.advantages - mean) / std
    mask = batch.active
    policy_loss, ratio = clipped_surrogate_loss(log_prob, batch.old_log_prob, advantages, clip_range, mask)
    targets = policy.value_norm.normalize(batch.returns) if normalize_value else batch.returns
    value_loss = clipped_value_loss(values, batch.old_values, targets, clip_range_vf, huber_delta, mask)
    entropy_loss = -masked_mean(entropy, mask)
    with th.no_grad():
        # SB3's estimator of KL(old || new) (http://joschu.net/blog/kl-approx.html), for logging and target_kl.
        log_ratio = log_prob - batch.old_log_prob
        approx_kl = masked_mean((th.exp(log_ratio) - 1) - log_ratio, mask)
        clip_fraction = masked_mean(((ratio - 1.0).abs() > clip_range).float(), mask)
    return {
        "loss": policy_loss + ent_coef * entropy_loss + vf_coef * value_loss,
        "policy_gradient_loss": policy_loss,
        "value_loss": value_loss,
        "entropy_loss": entropy_loss,
        "approx_kl": approx_kl,
        "clip_fraction": clip_fraction,
    }
