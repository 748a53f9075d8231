"""
``ValueNorm``: running mean and standard deviation of value targets (MAPPO's value normalisation).

Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games" (Sec. 5.1, "value
normalization"): the value network regresses *normalised* returns ``(R - mu) / sigma``, where ``mu`` and ``sigma``
are running statistics of the returns seen so far, and its outputs are de-normalised (``v * sigma + mu``) wherever
a value in reward units is needed (GAE, time-limit bootstrapping). The statistics follow the reference
implementation's ``ValueNorm`` (marlbenchmark/on-policy): exponential moving averages of the mean and the mean
square with weight ``beta`` per update and an Adam-style debiasing term, so that early updates are not pulled
towards the zero initial values, and a floor on the variance so that near-constant returns are not blown up.
"""

import torch as th
from torch import nn


class ValueNorm(nn.Module):
    """
    Running statistics of a scalar target and the affine map to and from its normalised scale.

    The statistics are buffers (not parameters): they are saved with the policy's ``state_dict`` and never
    touched by an optimizer.

    :param beta: Weight of the old statistics at each update; with the reference's 0.99999 the running mean is
        (after debiasing) almost exactly the equal-weight mean over all updates so far
    :param epsilon: Floor of the debiasing term (avoids dividing by zero before the first update)
    :param min_var: Floor of the variance (the reference's 1e-2)
    """

    running_mean: th.Tensor
    running_mean_sq: th.Tensor
    debiasing_term: th.Tensor

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5, min_var: float = 1e-2) -> None:
        super().__init__()
        if not 0.0 < beta < 1.0:
            raise ValueError(f"ValueNorm's beta must be in (0, 1), got {beta!r}.")
        self.beta, self.epsilon, self.min_var = beta, epsilon, min_var
        self.register_buffer("running_mean", th.zeros(()))
        self.register_buffer("running_mean_sq", th.zeros(()))
        self.register_buffer("debiasing_term", th.zeros(()))

    def mean_var(self) -> tuple[th.Tensor, th.Tensor]:
        """The debiased running mean and variance (variance floored at ``min_var``)."""
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        var = (self.running_mean_sq / debias - mean**2).clamp(min=self.min_var)
        return mean, var

    @th.no_grad()
    def update(self, targets: th.Tensor) -> None:
        """One update with the mean and mean square of ``targets`` (any shape, reward units)."""
        targets = targets.detach().float()
        if targets.numel() == 0:
            return
        weight = self.beta
        self.running_mean.mul_(weight).add_(targets.mean() * (1.0 - weight))
        self.running_mean_sq.mul_(weight).add_((targets**2).mean() * (1.0 - weight))
        self.debiasing_term.mul_(weight).add_(1.0 - weight)

    def normalize(self, values: th.Tensor) -> th.Tensor:
        """Reward units -> the value network's normalised scale."""
        mean, var = self.mean_var()
        return (values.float() - mean) / var.sqrt()

    def denormalize(self, values: th.Tensor) -> th.Tensor:
        """The value network's normalised scale -> reward units."""
        mean, var = self.mean_var()
        return values.float() * var.sqrt() + mean

    def extra_repr(self) -> str:
        return f"beta={self.beta}, epsilon={self.epsilon}, min_var={self.min_var}"
