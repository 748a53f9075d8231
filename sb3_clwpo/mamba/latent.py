"""
MAMBA's discrete stochastic latents and their balanced KL (Egorov & Shpilman 2022, Sec. 4.1; DreamerV2, Hafner et al. 2021).

Each agent's stochastic state ``z^i_t`` is ``n_categoricals`` one-hot vectors of ``n_classes`` each, flattened to
``n_categoricals * n_classes``. Samples are straight-through (Bengio et al. 2013): the forward value is the sampled
one-hot, the backward pass is the gradient of the class probabilities, so the world model trains end to end through
its own samples.

The KL between posterior and prior is summed over the classes of a categorical and averaged over the categoricals
(as the reference ``jbr-ai-labs/mamba`` does, so its scale does not grow with ``n_categoricals``), then balanced:
``balance`` of it trains the prior towards the (stopped) posterior and ``1 - balance`` regularises the posterior
towards the (stopped) prior. DreamerV2's and MAMBA's ``balance`` is 0.8. MAMBA uses no free nats; ``free_nats > 0``
clips each side from below as DreamerV2 does.
"""

from typing import NamedTuple

import torch as th
import torch.nn.functional as F


class DiscreteLatent(NamedTuple):
    """A straight-through sample of ``n_categoricals`` one-hot categoricals with its distribution."""

    sample: th.Tensor  # (..., K * C): one-hot forward, gradient of ``probs`` backward
    logits: th.Tensor  # (..., K * C) fp32
    probs: th.Tensor  # (..., K, C) fp32


def straight_through_sample(logits: th.Tensor, n_categoricals: int, deterministic: bool = False) -> DiscreteLatent:
    """
    Sample ``z`` from ``n_categoricals`` categoricals of logits ``(..., K * C)`` with straight-through gradients.

    :param logits: Flat logits, the last axis ``n_categoricals * n_classes`` (categorical-major)
    :param n_categoricals: ``K``, the number of one-hot vectors
    :param deterministic: Take each categorical's mode instead of a sample (deterministic acting)
    :return: The flat straight-through sample, the fp32 logits and the ``(..., K, C)`` probabilities
    """
    if logits.shape[-1] % n_categoricals != 0:
        raise ValueError(f"logits' last axis {logits.shape[-1]} is not a multiple of n_categoricals={n_categoricals}.")
    logits = logits.float()
    grouped = logits.unflatten(-1, (n_categoricals, -1))
    probs = F.softmax(grouped, dim=-1)
    n_classes = probs.shape[-1]
    if deterministic:
        index = probs.argmax(dim=-1)
    else:
        index = th.multinomial(probs.reshape(-1, n_classes), 1).reshape(probs.shape[:-1])
    one_hot = F.one_hot(index, n_classes).to(probs.dtype)
    # Forward: the one-hot; backward: d/d(probs), the straight-through estimator of DreamerV2 and MAMBA.
    sample = one_hot + probs - probs.detach()
    return DiscreteLatent(sample.flatten(-2), logits, probs)


def categorical_kl(logits_q: th.Tensor, logits_p: th.Tensor, n_categoricals: int) -> th.Tensor:
    """
    ``KL(q || p)`` of ``n_categoricals`` independent categoricals, summed over classes and averaged over categoricals.

    :param logits_q: Flat logits of ``q`` (the posterior), ``(..., K * C)``
    :param logits_p: Flat logits of ``p`` (the prior), the same shape
    :param n_categoricals: ``K``
    :return: The KL per element, ``(...)``, fp32
    """
    log_q = F.log_softmax(logits_q.float().unflatten(-1, (n_categoricals, -1)), dim=-1)
    log_p = F.log_softmax(logits_p.float().unflatten(-1, (n_categoricals, -1)), dim=-1)
    return (log_q.exp() * (log_q - log_p)).sum(-1).mean(-1)


def balanced_categorical_kl(
    logits_q: th.Tensor, logits_p: th.Tensor, n_categoricals: int, balance: float = 0.8, free_nats: float = 0.0
) -> th.Tensor:
    """
    KL balancing (DreamerV2 Sec. 2.2, Eq. 2; MAMBA's world-model loss, Sec. 4.1):

    ``balance * max(free_nats, KL(sg(q) || p)) + (1 - balance) * max(free_nats, KL(q || sg(p)))``

    Both terms have the value of ``KL(q || p)``; the stop-gradients ``sg`` route the first term's gradient to the
    prior only and the second's to the posterior only.

    :param logits_q: Posterior logits ``(..., K * C)``
    :param logits_p: Prior logits ``(..., K * C)``
    :param n_categoricals: ``K``
    :param balance: Weight of the prior-training side, in ``[0, 1]`` (0.8: DreamerV2, MAMBA)
    :param free_nats: Lower clip of each side, ``>= 0`` (0: MAMBA, no free nats)
    :return: The balanced KL per element, ``(...)``; the caller averages it
    """
    if not 0.0 <= balance <= 1.0:
        raise ValueError(f"balance must be in [0, 1], got {balance}.")
    if free_nats < 0.0:
        raise ValueError(f"free_nats must be >= 0, got {free_nats}.")
    kl_prior = categorical_kl(logits_q.detach(), logits_p, n_categoricals)
    kl_post = categorical_kl(logits_q, logits_p.detach(), n_categoricals)
    return balance * kl_prior.clamp(min=free_nats) + (1.0 - balance) * kl_post.clamp(min=free_nats)
