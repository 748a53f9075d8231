"""
Lambda-returns over imagined latent trajectories of CLWPO (Yang et al., "Acting Beyond Learning", Eq. 11/12).

The critic regresses onto, and the actor maximises through analytic gradients, the exponentially
weighted average of the ``l``-step returns ``V_M^l`` of an imagined trajectory of ``h`` steps
(DreamerV1, Hafner et al. 2020, Eq. 6):

``V_lambda(s_tau) = (1 - lam) * sum_{m=1}^{h-tau-1} lam^{m-1} V^m(s_tau) + lam^{h-tau-1} V^{h-tau}(s_tau)``

computed here by the equivalent backward recursion. Each agent's trajectories stop at its own adaptive
rollout length ``h_i`` (Eq. 10), so the returns of one batch have per-trajectory horizons.
"""

import torch as th


def lambda_returns(
    rewards: th.Tensor,
    values: th.Tensor,
    continues: th.Tensor,
    gamma: float,
    lam: float,
    horizons: th.Tensor | int | None = None,
) -> tuple[th.Tensor, th.Tensor]:
    """
    Lambda-returns of imagined trajectories with per-trajectory horizons (Eq. 11/12).

    With ``h`` the horizon of a trajectory, ``G_h = v(s_h)`` and, for ``tau < h``,

    ``G_tau = r_{tau+1} + gamma * c_{tau+1} * ((1 - lam) * v(s_{tau+1}) + lam * G_{tau+1})``

    so the last step bootstraps from the value: ``G_{h-1} = r_h + gamma * c_h * v(s_h)``. This equals the
    paper's weighted average of ``m``-step returns ``V^m`` with discounts ``gamma^m prod c``. ``lam = 1`` gives
    the discounted return bootstrapped at ``h``, ``lam = 0`` one-step TD targets. ``v(s_0)`` is not used
    (no return depends on it); it is part of ``values`` so that the caller's value tensor lines up with
    the states.

    The result is differentiable in ``rewards``, ``values`` and ``continues`` (the actor is trained by
    analytic gradients through them); detach it for critic targets. Inputs beyond a trajectory's horizon
    (``tau >= h_b``, and ``values`` beyond ``s_{h_b}``) are ignored and get zero gradient, even if they hold
    inf or NaN; ``returns`` is 0 there. ``continues`` are not checked to lie in ``[0, 1]`` (that would cost
    a device sync).

    :param rewards: ``r_{tau+1}``, the reward on arriving at ``s_{tau+1}``, ``tau = 0..H-1`` (Eq. 11),
        shape ``(H, *batch)``
    :param values: ``v(s_tau)``, ``tau = 0..H`` (Eq. 11/12), shape ``(H + 1, *batch)``
    :param continues: ``c_{tau+1}`` in ``[0, 1]``, the predicted probability that ``s_{tau+1}`` is not
        terminal, shape ``(H, *batch)``
    :param gamma: Discount factor in ``[0, 1]``
    :param lam: The ``lambda`` of Eq. 11/12, in ``[0, 1]``
    :param horizons: Rollout length ``h_b`` of each trajectory (Eq. 10), integers in ``[1, H]``:
        an int tensor broadcastable to ``batch`` (e.g. ``(n_agents,)`` for a batch ``(B, n_agents)``), a
        Python int, or ``None`` for ``H`` everywhere. Trajectory ``b`` uses only its first ``h_b`` steps.
    :return: ``(returns, mask)``, both fp32 of shape ``(H, *batch)``: ``returns[tau] = G_tau`` where
        ``tau < h_b`` and 0 elsewhere; ``mask`` is 1 where ``tau < h_b`` and 0 elsewhere (for averaging losses)
    """
    if rewards.dim() < 1 or rewards.shape[0] < 1:
        raise ValueError(f"rewards must be (H, *batch) with H >= 1, got {tuple(rewards.shape)}.")
    horizon, batch_shape = rewards.shape[0], rewards.shape[1:]
    if continues.shape != rewards.shape:
        raise ValueError(f"continues must have the shape of rewards {tuple(rewards.shape)}, got {tuple(continues.shape)}.")
    if values.shape != (horizon + 1, *batch_shape):
        raise ValueError(f"values must be (H + 1, *batch) = {(horizon + 1, *batch_shape)}, got {tuple(values.shape)}.")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}.")
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lam must be in [0, 1], got {lam}.")

    device = rewards.device
    if horizons is None:
        horizons = horizon
    horizons = th.as_tensor(horizons)
    if horizons.dtype.is_floating_point or horizons.dtype.is_complex or horizons.dtype == th.bool:
        raise ValueError(f"horizons must be integers, got dtype {horizons.dtype}.")
    try:
        broadcast = th.broadcast_shapes(horizons.shape, batch_shape)
    except RuntimeError as error:
        raise ValueError(
            f"horizons of shape {tuple(horizons.shape)} do not broadcast to batch {tuple(batch_shape)}."
        ) from error
    if broadcast != batch_shape:
        raise ValueError(f"horizons of shape {tuple(horizons.shape)} do not broadcast to batch {tuple(batch_shape)}.")
    # One host sync per call (none when the horizons come from the CPU, as from TeammateErrorTracker).
    if horizons.numel() > 0 and (int(horizons.min()) < 1 or int(horizons.max()) > horizon):
        raise ValueError(f"horizons must lie in [1, H = {horizon}], got {horizons.tolist()}.")
    horizons = horizons.to(device=device, dtype=th.long).expand(batch_shape)

    steps = th.arange(horizon + 1, device=device).view(horizon + 1, *([1] * len(batch_shape)))
    active = steps[:-1] < horizons  # (H, *batch): tau < h_b
    # Zero the inputs beyond each horizon first: what the imagination produced there (possibly inf or NaN
    # from a diverged rollout) then cannot reach the returns or, as 0 * NaN, the gradients, and the
    # recursion gives G_tau = 0 + gamma * 0 * (...) = 0 for tau >= h, so the returns need no masking.
    zero = th.zeros((), device=device)
    rewards = th.where(active, rewards.float(), zero)
    continues = th.where(active, continues.float(), zero)
    values = th.where(steps <= horizons, values.float(), zero)
    returns = []
    next_return = values[horizon]
    for tau in reversed(range(horizon)):
        # At tau = h - 1 the return bootstraps from G_h = v(s_h) (the recursion itself gives G_h = 0).
        next_return = th.where(tau + 1 >= horizons, values[tau + 1], next_return)
        next_return = rewards[tau] + gamma * continues[tau] * ((1.0 - lam) * values[tau + 1] + lam * next_return)
        returns.append(next_return)
    return th.stack(returns[::-1]), active.float()
