"""
Loss terms of the contrastive variational bound (CVB) of CLWPO (Yang et al., "Acting Beyond Learning", Eq. 7).

Eq. 7 lower-bounds the log-likelihood of the joint trajectory with

- an InfoNCE term ``ln p(s_t | o_t) - ln sum_o' p(s_t | o')`` between the global latent ``s_t`` and the
  joint observation ``o_t``, with the other observations of the batch as negatives (``info_nce``);
- a reward likelihood (a plain regression loss, left to the caller);
- a transition KL ``KL(q(s_t | ...) || p(s_t | s_{t-1}, a_{t-1}))`` between the posterior and the learned
  prior (``gaussian_kl``, or ``balanced_kl`` with DreamerV2-style balancing and free nats);
- a VAE KL of the local latents to ``N(0, I)`` (``standard_normal_kl``) and a local-latent reconstruction
  (again a regression loss left to the caller).

The functions return losses to *minimise* (negated bound terms). Every input is cast to fp32 with
``.float()``, because callers may run the networks that produce them under bf16 autocast, and the
matrix product of ``info_nce`` is taken with autocast disabled for the same reason.
"""

import torch as th
import torch.nn.functional as F


def gaussian_kl(mean_q: th.Tensor, std_q: th.Tensor, mean_p: th.Tensor, std_p: th.Tensor) -> th.Tensor:
    """
    ``KL(N(mean_q, std_q^2) || N(mean_p, std_p^2))`` of diagonal Gaussians, in closed form, summed over the last dim.

    The transition KL of Eq. 7, ``KL(q(s_t | s_{t-1}, a_{t-1}, o_t) || p(s_t | s_{t-1}, a_{t-1}))``, with
    ``q`` the posterior and ``p`` the learned prior.

    :param mean_q: Mean of the posterior ``q`` (Eq. 7), shape ``(..., d)``
    :param std_q: Standard deviation of ``q`` (positive), broadcastable to ``mean_q``
    :param mean_p: Mean of the prior ``p`` (Eq. 7), broadcastable to ``mean_q``
    :param std_p: Standard deviation of ``p`` (positive), broadcastable to ``mean_q``
    :return: The KL per element, shape ``(...)`` (the broadcast shape without its last dim)
    """
    mean_q, std_q, mean_p, std_p = mean_q.float(), std_q.float(), mean_p.float(), std_p.float()
    # log(std_p / std_q) + (std_q^2 + (mean_q - mean_p)^2) / (2 std_p^2) - 1/2, per dimension.
    var_ratio = (std_q / std_p).pow(2)
    mahalanobis = ((mean_q - mean_p) / std_p).pow(2)
    return 0.5 * (var_ratio + mahalanobis - 1.0 - var_ratio.log()).sum(dim=-1)


def standard_normal_kl(mean: th.Tensor, std: th.Tensor) -> th.Tensor:
    """
    ``KL(N(mean, std^2) || N(0, I))`` summed over the last dim: the VAE KL of the local latents in Eq. 7.

    :param mean: Mean of the local-latent posterior (Eq. 7), shape ``(..., d)``
    :param std: Its standard deviation (positive), broadcastable to ``mean``
    :return: The KL per element, shape ``(...)``
    """
    mean, std = mean.float(), std.float()
    var = std.pow(2)
    return 0.5 * (var + mean.pow(2) - 1.0 - var.log()).sum(dim=-1)


def balanced_kl(
    mean_q: th.Tensor,
    std_q: th.Tensor,
    mean_p: th.Tensor,
    std_p: th.Tensor,
    balance: float = 0.8,
    free_nats: float = 1.0,
) -> th.Tensor:
    """
    The transition KL of Eq. 7 with KL balancing and free nats (DreamerV2, Hafner et al. 2021; DreamerV3):

    ``balance * max(free_nats, KL(sg(q) || p)) + (1 - balance) * max(free_nats, KL(q || sg(p)))``

    with ``sg`` the stop-gradient. Both terms have the value of ``KL(q || p)``; they differ in where the
    gradient goes: the first trains only the prior ``p`` towards the posterior, the second only regularises
    the posterior ``q`` towards the prior. A large ``balance`` makes the prior learn faster than the
    posterior is pulled towards it, which avoids posterior collapse onto a poorly trained prior. The free
    nats stop the gradient of a term whose KL is already below ``free_nats`` (its value is then exactly
    ``free_nats``), so the latent keeps that much information about the observation for free.

    :param mean_q: Mean of the posterior ``q`` (Eq. 7), shape ``(..., d)``
    :param std_q: Standard deviation of ``q`` (positive)
    :param mean_p: Mean of the prior ``p(s_t | s_{t-1}, a_{t-1})`` (Eq. 7)
    :param std_p: Standard deviation of ``p`` (positive)
    :param balance: Weight of the prior-training term, in ``[0, 1]``
    :param free_nats: Lower clip of each KL term (nats summed over the last dim), ``>= 0``
    :return: The balanced KL per element, shape ``(...)``; the caller averages it
    """
    if not 0.0 <= balance <= 1.0:
        raise ValueError(f"balance must be in [0, 1], got {balance}.")
    if free_nats < 0.0:
        raise ValueError(f"free_nats must be >= 0, got {free_nats}.")
    # Stopping the gradient of one side makes the term route its gradient to the other side only.
    kl_prior = gaussian_kl(mean_q.detach(), std_q.detach(), mean_p, std_p)
    kl_post = gaussian_kl(mean_q, std_q, mean_p.detach(), std_p.detach())
    return balance * kl_prior.clamp(min=free_nats) + (1.0 - balance) * kl_post.clamp(min=free_nats)


def info_nce(
    anchors: th.Tensor, candidates: th.Tensor, temperature: float = 0.1, center: bool = True
) -> tuple[th.Tensor, th.Tensor]:
    """
    The contrastive term of Eq. 7, ``ln p(s_t | o_t) - ln sum_o' p(s_t | o')``, as an InfoNCE loss with in-batch negatives.

    Both inputs are centred on their batch mean (``center``) and L2-normalised, so the score of a pair is
    its cosine similarity divided by ``temperature``: ``logits = anchors @ candidates.T / temperature``.
    Row ``k`` holds the scores of latent ``k`` against every observation of the batch and its positive is
    column ``k``; the softmax runs along the row, i.e. the normalisation is over the observations ``o'``
    for a fixed latent ``s_t``, as in Eq. 7. The loss is the mean cross-entropy of the rows (the negated
    bound term, to minimise).

    :param anchors: Projections of the global latents ``s_t`` (Eq. 7), shape ``(N, D)``
    :param candidates: Embeddings of the joint observations ``o_t`` (Eq. 7), shape ``(N, D)``; row ``k``
        is the observation that produced latent ``k``
    :param temperature: Softmax temperature, ``> 0``
    :param center: Subtract each input's batch mean before normalising. Pixel frames of one task share
        most of their pixels, so uncentred embeddings of different observations have cosine similarities
        of about 0.99 and every row's logits are nearly equal: the loss then sits at ``ln N`` with too
        little gradient to leave it (measured on pistonball_5, ``benchmarks/results/archive/probes_0.1.0a0/infonce_probe.txt``)
    :return: ``(loss, accuracy)``: the mean cross-entropy (differentiable) and the fraction of rows whose
        largest score is the diagonal (detached, a diagnostic of how well the latents identify observations)
    """
    if anchors.shape != candidates.shape or anchors.dim() != 2:
        raise ValueError(
            f"anchors and candidates must both be (N, D) with the same shape, got {tuple(anchors.shape)} "
            f"and {tuple(candidates.shape)}."
        )
    if anchors.shape[0] < 2:
        raise ValueError(f"info_nce needs N >= 2 so that every row has a negative, got N = {anchors.shape[0]}.")
    if temperature <= 0.0:
        raise ValueError(f"temperature must be > 0, got {temperature}.")
    # Autocast would run the matmul in bf16 even on fp32 inputs; with a small temperature the rounding
    # of the cosine similarities (about 3 significant digits) is amplified into the logits.
    with th.autocast(device_type=anchors.device.type, enabled=False):
        anchors, candidates = anchors.float(), candidates.float()
        if center:
            anchors = anchors - anchors.mean(dim=0, keepdim=True)
            candidates = candidates - candidates.mean(dim=0, keepdim=True)
        anchors = F.normalize(anchors, dim=-1)
        candidates = F.normalize(candidates, dim=-1)
        logits = anchors @ candidates.T / temperature
        labels = th.arange(logits.shape[0], device=logits.device)
        loss = F.cross_entropy(logits, labels)
        accuracy = (logits.detach().argmax(dim=-1) == labels).float().mean()
    return loss, accuracy


def variance_hinge(latents: th.Tensor, target_std: float = 1.0, eps: float = 1e-4) -> th.Tensor:
    """
    A term that keeps the latents' variation between states from collapsing (not in the paper; VICReg's
    variance term, Bardes et al. 2022): ``sum_d relu(target_std - sqrt(Var_batch(x_d) + eps))``.

    InfoNCE on centred, L2-normalised projections (``info_nce``) does not see the latent's scale, while the
    VAE KL, the transition KL and the posterior's std floor all reward a smaller one: left alone, the latents
    that the policies read varied by a std of 0.010 per dimension between states on cooperative pong, and the
    critics' Q was the same for every state. The hinge is zero once every dimension's std over the batch
    reaches ``target_std``. It is summed over dimensions (as the KL terms are), so that the push on each
    dimension does not shrink with the latent's width: against the VAE KL's pull of ``vae_kl_scale * x`` per
    dimension, it holds a std of at least ``min(target_std, 1 / vae_kl_scale)``.

    :param latents: ``(N, D)`` noise-free latents of ``N`` states of the batch
    :param target_std: The std per dimension below which the hinge pushes
    :param eps: Added to the variance before the square root (a finite gradient at zero variance)
    :return: The hinge, a scalar (fp32)
    """
    if latents.dim() != 2 or latents.shape[0] < 2:
        raise ValueError(f"latents must be (N, D) with N >= 2 states, got {tuple(latents.shape)}.")
    if target_std <= 0.0:
        raise ValueError(f"target_std must be > 0, got {target_std}.")
    std = (latents.float().var(dim=0) + eps).sqrt()
    return F.relu(target_std - std).sum()
