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
- local_contrastive (opt-in, not in the paper, ``local_contrast.py``): each agent's InfoNCE between its
  noise-free local latent and its own observation embedding, weighted by ``local_contrastive_weight``.
"""

from typing import NamedTuple

import torch as th
import torch.nn.functional as F

from sb3_clwpo.clwpo.cvb import balanced_kl, info_nce, standard_normal_kl
from sb3_clwpo.clwpo.local_contrast import local_info_nce
from sb3_clwpo.clwpo.world_model import LatentWorld, Posterior, RepresentationModel, symlog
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
    local_contrastive: th.Tensor  # mean per-agent InfoNCE loss (0 unless local_contrastive_weight > 0)
    local_contrastive_accuracy: th.Tensor


def _masked_mean(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    return (values * mask).sum() / mask.sum().clamp(min=1.0)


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
    center: bool = True,
    noise_free_anchor: bool = True,
    local_contrastive_weight: float = 0.0,
) -> CVBLoss:
    """
    Eq. 7 over a window batch.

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
    :param center: Centre InfoNCE's inputs on their batch mean (see ``info_nce``)
    :param noise_free_anchor: Score ``Posterior.policy_global`` in InfoNCE; False scores the sample ``s_t``
        (both settings are kept for ``benchmarks/infonce_probe.py``, which measures why the default is True)
    :param local_contrastive_weight: Weight of the per-agent InfoNCE of ``local_contrast.py``; ``> 0`` needs
        a world built with ``local_contrast=True``
    """
    global_latent = posterior.global_latent
    not_first = 1.0 - data.is_first
    if world.contrastive:
        # The anchor is the noise-free s_t (the VAE encoder's mean on the local means): the two sampling
        # steps' noise (std ~0.7 at the start) buries the small differences between frames of one task, and
        # InfoNCE on samples stays at ln N (benchmarks/results/infonce_probe.txt).
        anchor = posterior.policy_global if noise_free_anchor else global_latent
        anchors, candidates = world.contrastive_anchors(anchor), world.contrastive_candidates(posterior.embed)
        contrastive, accuracy = info_nce(anchors, candidates, temperature, center)
    else:
        target = data.observations.float() * representation.encoder.scale
        prediction = world.decoder(th.cat([posterior.hidden, posterior.local], dim=-1)).float()
        contrastive = 0.5 * (prediction - target).pow(2).flatten(3).sum(-1).mean()
        accuracy = th.zeros((), device=global_latent.device)
    reward_error = 0.5 * (world.reward(global_latent).float() - symlog(data.rewards)).pow(2).sum(-1)
    reward = _masked_mean(reward_error, not_first)
    continuation = F.binary_cross_entropy_with_logits(
        world.continuation(global_latent).float().squeeze(-1), 1.0 - data.terminated
    )
    prior_mean, prior_std = world.prior(global_latent[:, :-1], prev_actions[:, 1:])
    kl_terms = balanced_kl(
        posterior.global_mean[:, 1:], posterior.global_std[:, 1:], prior_mean, prior_std, kl_balance, free_nats
    )
    kl = _masked_mean(kl_terms, not_first[:, 1:])
    vae_kl = standard_normal_kl(posterior.global_mean, posterior.global_std).mean()
    decoded = representation.decode_local(global_latent).float()
    vae_rec = 0.5 * (decoded - posterior.local.detach()).pow(2).sum(-1).mean()
    total = contrastive + reward + continuation + kl_scale * kl + vae_kl_scale * vae_kl + vae_rec
    local_term = local_accuracy = th.zeros((), device=global_latent.device)
    if local_contrastive_weight > 0.0:
        if world.local_state is None:
            raise ValueError(
                "local_contrastive_weight > 0 needs the per-agent state model: build the policy with "
                "policy_kwargs={'local_contrastive': True} (CLWPO does so when local_contrastive_weight > 0)."
            )
        local_term, local_accuracy = local_info_nce(
            world.local_state, posterior.local_mean, posterior.embed, temperature, center
        )
        total = total + local_contrastive_weight * local_term
    return CVBLoss(total, contrastive, accuracy, reward, continuation, kl, vae_kl, vae_rec, local_term, local_accuracy)
