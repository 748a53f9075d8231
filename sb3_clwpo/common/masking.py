"""Reductions over the entries of a batch that count: agents that act, steps inside an episode."""

import torch as th


def masked_mean(values: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """
    Mean of ``values`` over the entries where ``mask`` is 1 (0 when there are none).

    The algorithms' losses average with it, so that agents that have left an episode and transitions across a reset
    count in neither the sum nor the count (CLWPO's imagination losses weight the sum, so they write out their own).

    :param values: Any shape
    :param mask: 0/1 weights (or non-negative counts, for a weighted mean), broadcastable to ``values``. The count
        is ``mask.sum()``: a mask broadcast over an axis of ``values`` counts each of its entries once, so that axis is
        summed, not averaged
    """
    return (values * mask).sum() / mask.sum().clamp(min=1.0)
