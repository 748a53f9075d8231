"""
Teammate-model errors and the adaptive rollout length of CLWPO (Yang et al., "Acting Beyond Learning", Eq. 8-10).

Every agent ``i`` keeps a model of each teammate ``j != i`` and imagines its teammates' actions with it
during latent rollouts. The worse those models are, the sooner imagined trajectories drift away from
what the team would really do, so agent ``i`` rolls out for fewer steps. Errors are stored as an
``(n, n)`` matrix ``errors[i, j]``: how badly agent ``i``'s model predicts teammate ``j``; the diagonal
(an agent has no model of itself) is ignored everywhere and set to 0 where produced.
"""

from typing import Any

import torch as th
import torch.nn.functional as F


def _off_diagonal(n_agents: int, device: th.device) -> th.Tensor:
    """Boolean ``(n, n)`` mask, ``True`` off the diagonal (the pairs ``i != j`` of an agent and a teammate)."""
    return ~th.eye(n_agents, dtype=th.bool, device=device)


def _check_pair_shapes(policy: th.Tensor, model: th.Tensor, policy_name: str, model_name: str, last: str) -> None:
    """``policy`` must be ``(B, n, k)`` and ``model`` ``(B, n, n, k)`` (agent i's model of teammate j)."""
    if policy.dim() != 3:
        raise ValueError(f"{policy_name} must be (B, n, {last}), got {tuple(policy.shape)}.")
    batch, n_agents, width = policy.shape
    if model.shape != (batch, n_agents, n_agents, width):
        raise ValueError(
            f"{model_name} must be (B, n, n, {last}) = {(batch, n_agents, n_agents, width)}, got {tuple(model.shape)}."
        )


def discrete_teammate_error(policy_probs: th.Tensor, model_probs: th.Tensor) -> th.Tensor:
    """
    Error of every agent's teammate models for discrete actions (Eq. 8): the mean total-variation distance
    ``0.5 * sum_a |pi_j(a | s^j) - pi_hat_ij(a | s^i)|`` between teammate ``j``'s current policy and agent
    ``i``'s model of it.

    Differentiable in both inputs; detach the result when it is only used as a statistic.

    :param policy_probs: Teammates' current policies ``pi_j(. | s^j)`` (Eq. 8), shape ``(B, n, A)``
    :param model_probs: Agent ``i``'s model of teammate ``j`` (Eq. 8), shape ``(B, n, n, A)``, indexed
        ``[b, i, j, :]``; the diagonal ``[b, i, i, :]`` is ignored
    :return: ``errors[i, j]`` averaged over ``B``, shape ``(n, n)``, zero on the diagonal
    """
    _check_pair_shapes(policy_probs, model_probs, "policy_probs", "model_probs", "A")
    n_agents = policy_probs.shape[1]
    # policy_probs[:, None] puts teammate j's policy on the last agent axis, against model [b, i, j].
    total_variation = 0.5 * (policy_probs.float().unsqueeze(1) - model_probs.float()).abs().sum(dim=-1)
    return total_variation.mean(dim=0) * _off_diagonal(n_agents, policy_probs.device)


def continuous_teammate_error(policy_actions: th.Tensor, model_actions: th.Tensor) -> th.Tensor:
    """
    Error of every agent's teammate models for continuous actions (Eq. 9): the mean smooth-L1 (Huber,
    ``beta = 1``) loss, ``0.5 x^2`` if ``|x| < 1`` else ``|x| - 0.5``, summed over the action dims, between
    teammate ``j``'s deterministic action and agent ``i``'s model of it.

    Differentiable in both inputs; detach the result when it is only used as a statistic.

    :param policy_actions: Teammates' deterministic actions ``mu_j(s^j)`` (Eq. 9), shape ``(B, n, d)``
    :param model_actions: Agent ``i``'s model of teammate ``j`` (Eq. 9), shape ``(B, n, n, d)``, indexed
        ``[b, i, j, :]``; the diagonal is ignored
    :return: ``errors[i, j]`` averaged over ``B``, shape ``(n, n)``, zero on the diagonal
    """
    _check_pair_shapes(policy_actions, model_actions, "policy_actions", "model_actions", "d")
    batch, n_agents, act_dim = policy_actions.shape
    target = policy_actions.float().unsqueeze(1).expand(batch, n_agents, n_agents, act_dim)
    huber = F.smooth_l1_loss(model_actions.float(), target, reduction="none", beta=1.0).sum(dim=-1)
    return huber.mean(dim=0) * _off_diagonal(n_agents, policy_actions.device)


def _check_k(k: int) -> None:
    if k < 1:
        raise ValueError(f"The maximum rollout length k must be >= 1, got {k}.")


def adaptive_rollout_length(errors: th.Tensor, k: int) -> th.Tensor:
    """
    Per-agent rollout length from the teammate-model errors (Eq. 10).

    Eq. 10 is printed as ``h_i = k * ceil(min_j eps_ij / max_j eps_ij)``; with positive errors the ratio
    lies in ``(0, 1]`` and rounds up to 1, so the printed formula always gives ``k`` and would make the
    adaptive length a no-op. The intended reading, implemented here, puts ``k`` inside the ceiling:

    ``h_i = max(1, ceil(k * min_{j != i} eps_ij / max_{j != i} eps_ij))``

    so an agent whose teammate models are uneven (one teammate much worse predicted than another) rolls
    out for fewer steps, and one whose models are uniformly good or bad uses the full ``k``. Details:

    - the diagonal ``i == j`` is excluded from the min and max;
    - if ``max_j eps_ij == 0`` (perfect models) ``h_i = k``;
    - with ``n = 2`` every agent has a single teammate, min = max, so ``h = k`` for both agents;
    - the product ``k * ratio`` is shrunk by a relative ``1e-5`` before the ceiling, so that a ratio that is
      ``m / k`` up to fp32 rounding (e.g. errors 0.1 and 0.5 with ``k = 5``) gives ``m`` and not ``m + 1``.

    :param errors: Teammate-model errors ``eps_ij`` (Eq. 8/9), shape ``(n, n)``, ``n >= 2``, non-negative
        off the diagonal (e.g. from ``discrete_teammate_error`` or a ``TeammateErrorTracker``)
    :param k: Maximum rollout length (Eq. 10), ``>= 1``
    :return: ``h_i`` as an int64 tensor of shape ``(n,)``, each in ``[1, k]``, on ``errors.device``
    """
    _check_k(k)
    if errors.dim() != 2 or errors.shape[0] != errors.shape[1] or errors.shape[0] < 2:
        raise ValueError(f"errors must be a square (n, n) matrix with n >= 2, got {tuple(errors.shape)}.")
    errors = errors.detach().float()
    off_diagonal = _off_diagonal(errors.shape[0], errors.device)
    min_error = errors.masked_fill(~off_diagonal, float("inf")).amin(dim=1)
    max_error = errors.masked_fill(~off_diagonal, float("-inf")).amax(dim=1)
    # max == 0 means every teammate model is perfect: nothing to be cautious about (and avoids 0 / 0).
    ratio = th.where(max_error > 0, min_error / max_error.clamp(min=th.finfo(th.float32).tiny), th.ones_like(max_error))
    lengths = th.ceil(k * ratio * (1.0 - 1e-5)).clamp(min=1, max=k)
    return lengths.long()


def fixed_rollout_length(n_agents: int, k: int, device: th.device | str = "cpu") -> th.Tensor:
    """
    The non-adaptive baseline of Eq. 10: every agent rolls out for ``k`` steps.

    :param n_agents: Number of agents
    :param k: Rollout length (Eq. 10), ``>= 1``
    :param device: Device of the result
    :return: int64 tensor of shape ``(n_agents,)`` filled with ``k``
    """
    _check_k(k)
    if n_agents < 1:
        raise ValueError(f"n_agents must be >= 1, got {n_agents}.")
    return th.full((n_agents,), k, dtype=th.long, device=device)


class TeammateErrorTracker:
    """
    Exponential moving average of the teammate-model error matrix over updates.

    A single mini-batch gives a noisy estimate of Eq. 8/9, and a ratio of noisy minima and maxima (Eq. 10)
    is noisier still; smoothing keeps the rollout lengths from jumping between updates. Before the first
    update the matrix is 1 off the diagonal (all teammates equally well modelled), so the adaptive length
    starts at ``k``. The matrix is kept detached, in fp32, on the CPU: it is an ``(n, n)`` statistic, and
    the rollout loop needs the lengths on the host anyway.

    :param n_agents: Number of agents ``n >= 2``
    :param decay: EMA decay in ``[0, 1)``: ``new = decay * old + (1 - decay) * errors``; 0 keeps only the
        latest errors
    """

    def __init__(self, n_agents: int, decay: float = 0.99) -> None:
        if n_agents < 2:
            raise ValueError(f"TeammateErrorTracker needs n_agents >= 2 (an agent needs a teammate), got {n_agents}.")
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"decay must be in [0, 1), got {decay}.")
        self.n_agents = n_agents
        self.decay = float(decay)
        self.n_updates = 0
        self._errors = _off_diagonal(n_agents, th.device("cpu")).float()

    @property
    def errors(self) -> th.Tensor:
        """A copy of the smoothed ``(n, n)`` error matrix (zero on the diagonal)."""
        return self._errors.clone()

    def update(self, errors: th.Tensor) -> th.Tensor:
        """
        Fold a new error matrix into the average. The first update replaces the initial matrix, so that
        the arbitrary initial ones do not linger for ``~1 / (1 - decay)`` updates.

        :param errors: Teammate-model errors ``eps_ij`` (Eq. 8/9) of one update, shape ``(n, n)``,
            non-negative and finite off the diagonal; the diagonal is ignored
        :return: A copy of the smoothed matrix
        """
        if errors.shape != (self.n_agents, self.n_agents):
            raise ValueError(f"errors must be ({self.n_agents}, {self.n_agents}), got {tuple(errors.shape)}.")
        # masked_fill rather than a product with the mask, so that even a NaN on the diagonal is ignored.
        new = errors.detach().float().cpu().masked_fill(~_off_diagonal(self.n_agents, th.device("cpu")), 0.0)
        # A NaN or negative entry would poison the average for good; fail at the source instead.
        if not bool(th.isfinite(new).all()) or bool((new < 0).any()):
            raise ValueError(f"errors must be finite and non-negative, got {new}.")
        if self.n_updates == 0:
            self._errors = new
        else:
            self._errors = self.decay * self._errors + (1.0 - self.decay) * new
        self.n_updates += 1
        return self.errors

    def state_dict(self) -> dict[str, Any]:
        """Plain tensors and numbers, picklable by SB3's ``save``."""
        return {"n_agents": self.n_agents, "decay": self.decay, "n_updates": self.n_updates, "errors": self.errors}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """
        Restore a state from ``state_dict``.

        :param state_dict: As returned by ``state_dict``; its ``n_agents`` must match
        """
        if int(state_dict["n_agents"]) != self.n_agents:
            raise ValueError(f"State for {state_dict['n_agents']} agents loaded into a tracker for {self.n_agents}.")
        errors = th.as_tensor(state_dict["errors"]).detach().float().cpu()
        if errors.shape != (self.n_agents, self.n_agents):
            raise ValueError(f"errors must be ({self.n_agents}, {self.n_agents}), got {tuple(errors.shape)}.")
        self.decay = float(state_dict["decay"])
        self.n_updates = int(state_dict["n_updates"])
        self._errors = errors.clone()

    def __repr__(self) -> str:
        return f"TeammateErrorTracker(n_agents={self.n_agents}, decay={self.decay}, n_updates={self.n_updates})"
