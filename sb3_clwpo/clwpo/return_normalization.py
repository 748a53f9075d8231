"""
Percentile return normalisation of CLWPO's imagination actor loss (DreamerV3, Hafner et al. 2023, Sec. 3).

Eq. 11 maximises imagined lambda-returns, whose scale is the task's reward scale: about 1 per step on
cooperative pong, tens per step on pistonball. Left as it is, the imagination term of the HPO actor loss
is either negligible beside the MASAC term or swamps it, and a fixed entropy weight means something else
on every task. DreamerV3 divides the returns (or advantages) by

``S = max(1, EMA(P95(R) - P5(R)))``

the exponential moving average, over updates, of the range between the 5th and 95th percentiles of the
batch's returns. The ``max(1, .)`` only scales large returns down: small returns are not amplified (which
would amplify their noise), and the percentiles ignore outliers of a diverging rollout.
"""

import torch as th


class ReturnNormalizer:
    """
    ``S = max(limit, EMA(P_high - P_low))`` of the returns seen so far.

    :param decay: EMA decay in ``[0, 1)``; the first update replaces the initial value
    :param low: Lower percentile, in ``[0, 100)``
    :param high: Upper percentile, in ``(low, 100]``
    :param limit: Smallest scale (1: returns are never scaled up)
    """

    def __init__(self, decay: float = 0.99, low: float = 5.0, high: float = 95.0, limit: float = 1.0) -> None:
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"decay must be in [0, 1), got {decay}.")
        if not 0.0 <= low < high <= 100.0:
            raise ValueError(f"The percentiles must satisfy 0 <= low < high <= 100, got low={low}, high={high}.")
        if limit <= 0.0:
            raise ValueError(f"limit must be > 0, got {limit}.")
        self.decay, self.low, self.high, self.limit = float(decay), float(low), float(high), float(limit)
        self.range = 0.0
        self.n_updates = 0

    @property
    def scale(self) -> float:
        """The current divisor ``S``."""
        return max(self.limit, self.range)

    def update(self, returns: th.Tensor, mask: th.Tensor | None = None) -> float:
        """
        Fold the percentile range of a batch of returns into the average.

        :param returns: Returns of any shape (detached inside)
        :param mask: 1 where ``returns`` count (imagined steps within their horizon), broadcastable to ``returns``
        :return: The new scale ``S``
        """
        values = returns.detach().float()
        if mask is not None:
            values = values[mask.expand_as(values) > 0]
        values = values.flatten()
        if values.numel() == 0:
            return self.scale
        quantiles = th.quantile(values, th.tensor([self.low / 100.0, self.high / 100.0], device=values.device))
        batch_range = float(quantiles[1] - quantiles[0])
        if self.n_updates == 0:
            self.range = batch_range
        else:
            self.range = self.decay * self.range + (1.0 - self.decay) * batch_range
        self.n_updates += 1
        return self.scale

    def __repr__(self) -> str:
        return f"ReturnNormalizer(scale={self.scale:.4g}, n_updates={self.n_updates})"
