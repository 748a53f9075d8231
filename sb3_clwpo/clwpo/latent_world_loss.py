"""
The CVB objective of Eq. 7 on one posterior pass, and the teammate-model loss of Eq. 8-9.

``cvb_loss`` combines the terms of ``cvb.py`` over ``(B, T)`` windows (row layout of
``MultiAgentSequenceSamples``: row ``t`` holds ``o_t``, ``a_{t-1}``, ``r_t`` and the flags of ``o_t``):

- contrastive: InfoNCE between the noise-free ``s_t`` (``Posterior.policy_global``) and the joint
  observation embedding of ``o_t``, the other ``B * T - 1`` rows of the batch as negatives, both centred
  on the batch mean (or, with ``contrastive=False``, pixel reconstruction);
- reward: Gaussian log-likelihood (unit variance) of ``symlog(r_t)`` given ``s_t``, per agent, on rows that
  are not episode starts (their reward slot is empty); the symlog scale (DreamerV3) keeps pistonball's
  heavy-tailed rewards (std ~7, tails of +-45 per agent and step) from swamping the other terms;
- continuation: Bernoulli log-likelihood of ``1 - terminated_t`` given ``s_t``;
- kl: balanced transition KL between the posterior ``s_t`` and ``p(s_t | s_{t-1}, a_{t-1})`` for rows
  whose predecessor is in the same episode;
- vae_kl / vae_rec: ``KL(q(s_t | s^1..n_t) || N(0, I))`` and ``-log p(s^i_t | s_t)`` with a
  stop-gradient on the reconstruction target ``s^i_t``;
- embed (not in the paper): ``-log p(e^i_t | h^i_t, s^i_t)`` of the embedding head (unit-variance Gaussian),
  with a stop-gradient on the encoder output it predicts: imagined states have no observation, so their
  features take ``e^i`` from this head;
- variance (not in the paper, ``cvb.variance_hinge``): the hinge that keeps the noise-free global latent
  (what InfoNCE scores and imagination starts from) varying between the batch's states, weighted by
  ``variance_weight``.
"""

from typing import NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_clwpo.clwpo.cvb import balanced_kl, info_nce, standard_normal_kl, variance_hinge
from sb3_clwpo.clwpo.world_model import LatentWorld, Posterior, RepresentationModel, symlog
from sb3_clwpo.common.masking import masked_mean
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples


class CVBLoss(NamedTuple):
    """Every term of Eq. 7 (as losses to minimise) and their weighted sum."""

    total: th.Tensor
    contrastive: th.Tensor  # InfoNCE loss, or the pixel reconstruction error when not contrastive
    contrastive_accuracy: th.Tensor  # fraction of s_t whose best-scoring observation is its own (0 without InfoNCE)
    reward: th.Tensor
    continuation: th.Tensor
    kl: th.Tensor
    vae_kl: th.Tensor
    vae_rec: th.Tensor
    variance: th.Tensor  # the variance hinge of the global latent
    embed: th.Tensor  # the embedding head's error on the encoder output e^i_t


def cvb_loss(
    representation: RepresentationModel,
    world: LatentWorld,
    posterior: Posterior,
    data: MultiAgentSequenceSamples,
    prev_actions: th.Tensor,
    kl_scale: float = 1.0,
    kl_balance: float = 0.8,
    free_nats: float = 1.0,
    vae_kl_scale: float = 0.1,
    temperature: float = 0.1,
    variance_weight: float = 1.0,
) -> CVBLoss:
    """
    Eq. 7 over a window batch, plus the variance hinge.

    :param representation: The representation model (VAE decoder)
    :param world: The latent world (transition, heads, state model or pixel decoder)
    :param posterior: ``representation.observe(...)`` on ``data``
    :param data: The sampled windows
    :param prev_actions: ``(B, T, n, A)`` encoded ``a_{t-1}`` (as given to ``observe``)
    :param kl_scale: Weight of the transition KL
    :param kl_balance: KL balancing (weight of the prior-training side)
    :param free_nats: Free nats of the transition KL
    :param vae_kl_scale: Weight of the VAE KL
    :param temperature: InfoNCE temperature
    :param variance_weight: Weight of the variance hinge (0: Eq. 7 alone)
    """
    global_latent = posterior.global_latent
    not_first = 1.0 - data.is_first
    if world.contrastive:
        # The anchor is the noise-free s_t (the VAE encoder's mean on the local means): the two sampling
        # steps' noise (std ~0.7 at the start) buries the small differences between frames of one task, and
        # InfoNCE on samples stays at ln N (benchmarks/results/archive/probes_0.1.0a0/infonce_probe.txt).
        anchors = world.contrastive_anchors(posterior.policy_global)
        candidates = world.contrastive_candidates(posterior.embed)
        contrastive, accuracy = info_nce(anchors, candidates, temperature)
    else:
        target = data.observations.float() * representation.encoder.scale
        prediction = world.decoder(th.cat([posterior.hidden, posterior.local], dim=-1)).float()
        contrastive = 0.5 * (prediction - target).pow(2).flatten(3).sum(-1).mean()
        accuracy = th.zeros((), device=global_latent.device)
    reward_error = 0.5 * (world.reward(global_latent).float() - symlog(data.rewards)).pow(2).sum(-1)
    reward = masked_mean(reward_error, not_first)
    continuation = F.binary_cross_entropy_with_logits(
        world.continuation(global_latent).float().squeeze(-1), 1.0 - data.terminated
    )
    prior_mean, prior_std = world.prior(global_latent[:, :-1], prev_actions[:, 1:])
    kl_terms = balanced_kl(
        posterior.global_mean[:, 1:], posterior.global_std[:, 1:], prior_mean, prior_std, kl_balance, free_nats
    )
    kl = masked_mean(kl_terms, not_first[:, 1:])
    vae_kl = standard_normal_kl(posterior.global_mean, posterior.global_std).mean()
    decoded = representation.decode_local(global_latent).float()
    vae_rec = 0.5 * (decoded - posterior.local.detach()).pow(2).sum(-1).mean()
    # Only the global latent: a hinge on the unbounded local means let them drift (the local-latent
    # reconstruction grew from 14 to 1700 in 700 updates on pistonball_5, docs/experiments.md).
    variance = variance_hinge(posterior.policy_global.flatten(0, 1))
    # The embedding head learns e^i from [h^i, s^i] (imagination's features); its input is not detached, so the
    # local latents also learn to carry what their own agent's encoder output shows.
    predicted = representation.predict_embed(posterior.hidden, posterior.local_mean).float()
    embed = 0.5 * (predicted - posterior.embed.detach().float()).pow(2).sum(-1).mean()
    total = contrastive + reward + continuation + kl_scale * kl + vae_kl_scale * vae_kl + vae_rec
    total = total + variance_weight * variance + embed
    return CVBLoss(total, contrastive, accuracy, reward, continuation, kl, vae_kl, vae_rec, variance, embed)
