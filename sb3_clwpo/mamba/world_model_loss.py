"""
MAMBA's world-model loss on one posterior pass (Egorov & Shpilman 2022, Sec. 4.1; the reference's ``model_loss``).

Over ``(B, T)`` windows (row layout of ``MultiAgentSequenceSamples``: row ``t`` holds ``o_t``, ``a_{t-1}``, ``r_t``
and the flags of ``o_t``), averaged over agents:

- reconstruction: Huber (smooth L1) error of the decoded frames ``p(o^i_t | h^i_t, z^i_t)`` in ``[0, 1]`` pixel
  units, summed over pixels (for pixels in ``[0, 1]`` it is half the squared error, a unit-variance Gaussian), for
  the agents still in the episode;
- reward: half squared error of ``r^i_t`` from ``[h^i_t, z^i_{t-1}]`` (a unit-variance Gaussian, as DreamerV2), on
  rows whose predecessor is in the same episode (for the agents that acted there). The reference uses a Huber error,
  which for errors above 1 fits the median: on pistonball 46% of the per-step rewards lie outside [-1, 1] (from -12
  to 14, mean 0.24) and the median is the time penalty -0.1, so the Huber head predicted -0.1 everywhere, imagination
  had no reward to learn from and MAMBA's first cpu run did not learn (docs/experiments.md);
- continuation: Bernoulli log-likelihood of ``1 - terminated_t`` from the same features and rows;
- kl: the balanced KL of the discrete latents (``latent.balanced_categorical_kl``), every row.
"""

from typing import NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_clwpo.common.masking import masked_mean
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from sb3_clwpo.mamba.latent import balanced_categorical_kl
from sb3_clwpo.mamba.world_model import MAMBAWorldModel, Posterior


class WorldModelLoss(NamedTuple):
    """Every term of the world-model loss and their weighted sum."""

    total: th.Tensor
    reconstruction: th.Tensor
    reward: th.Tensor
    continuation: th.Tensor
    kl: th.Tensor


def world_model_loss(
    world_model: MAMBAWorldModel,
    posterior: Posterior,
    data: MultiAgentSequenceSamples,
    kl_scale: float = 1.0,
    kl_balance: float = 0.8,
    free_nats: float = 0.0,
    reward_scale: float = 1.0,
) -> WorldModelLoss:
    """
    The world-model loss over a window batch.

    :param world_model: The world model
    :param posterior: ``world_model.observe(...)`` on ``data``
    :param data: The sampled windows
    :param kl_scale: Weight of the KL term (1 in the reference)
    :param kl_balance: KL balancing, the weight of the prior-training side (0.8)
    :param free_nats: Free nats of each KL side (0: the reference uses none)
    :param reward_scale: Weight of the reward term (1 in the reference)
    """
    features = world_model.features(posterior.hidden, posterior.latent)
    target = data.observations.float() * world_model.encoder.scale
    prediction = world_model.decoder(features).float()
    pixel_error = F.smooth_l1_loss(prediction, target, reduction="none").flatten(3).sum(-1)  # (B, T, n)
    reconstruction = masked_mean(pixel_error, data.active)
    # Row t + 1's reward and flags from [h_{t+1}, z_t], for rows whose predecessor is in the same episode.
    transition_features = world_model.reward_features(posterior.hidden[:, 1:], posterior.latent[:, :-1])
    # ... and for the agents that acted at t (not those that had left the episode).
    valid = (1.0 - data.is_first[:, 1:]).unsqueeze(-1) * data.active[:, :-1]  # (B, T - 1, n)
    reward_error = 0.5 * (world_model.predict_reward(transition_features).float() - data.rewards[:, 1:]).square()
    reward = masked_mean(reward_error, valid)
    continues = (1.0 - data.terminated[:, 1:]).unsqueeze(-1).expand(-1, -1, world_model.n_agents)
    continuation_error = F.binary_cross_entropy_with_logits(
        world_model.continuation_logits(transition_features), continues, reduction="none"
    )
    continuation = masked_mean(continuation_error, valid)
    kl = balanced_categorical_kl(
        posterior.post_logits, posterior.prior_logits, world_model.n_categoricals, kl_balance, free_nats
    ).mean()
    total = reconstruction + reward_scale * reward + continuation + kl_scale * kl
    return WorldModelLoss(total, reconstruction, reward, continuation, kl)
