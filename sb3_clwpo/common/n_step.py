"""
n-step soft TD targets on sampled windows (a departure from Eq. 4's one-step target; R2D2, Rainbow, DrQ-v2).

A window of ``T`` consecutive rows holds ``T - 1`` transitions. Row ``k`` stores the observation ``o_k``, the
reward ``r_k`` received on arriving there, whether ``o_k`` is terminal and whether it starts an episode. The
target of the transition from row ``t`` sums up to ``n`` rewards and bootstraps from the soft value of the last
row it reached:

    y_t = sum_{j=1..m} gamma^(j-1) r_{t+j} + gamma^m (1 - terminated_{t+m}) V(o_{t+m}),

where ``m <= n`` stops early at a terminal row (no bootstrap), before a row that starts a new episode (the episode
was cut by a time limit at ``t + m``: bootstrap there) and at the window's last row. ``n = 1`` is Eq. 4.
The rewards between ``t + 1`` and ``t + m`` come from the behaviour policy and the entropy bonuses of the
intermediate steps are left out, as in the n-step SAC variants of the literature; the gain is that one update
propagates value ``m`` steps instead of one.
"""

import torch as th


def n_step_td_target(
    rewards: th.Tensor,
    terminated: th.Tensor,
    is_first: th.Tensor,
    next_values: th.Tensor,
    gamma: float,
    n_steps: int,
) -> th.Tensor:
    """
    The n-step targets of every transition in a batch of windows.

    :param rewards: ``(B, T, n)`` the reward stored with each row (``r_k``)
    :param terminated: ``(B, T)`` 1 where row ``k`` is a terminal observation
    :param is_first: ``(B, T)`` 1 where row ``k`` starts an episode
    :param next_values: ``(B, T - 1, n)`` soft value of rows ``1 .. T - 1`` (``V(o_{t+1})`` of transition ``t``)
    :param gamma: Discount factor
    :param n_steps: Largest number of rewards summed (``n >= 1``)
    :return: ``(B, T - 1, n)`` the targets of the transitions from rows ``0 .. T - 2``; a transition whose next
        row starts an episode is not one, and its value is meaningless (the caller masks it)
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps!r}.")
    batch, length = terminated.shape
    transitions = length - 1
    # Pad n rows past the window: a padded row "starts an episode", so no chain reaches it.
    pad = n_steps
    rewards_p = th.cat([rewards, rewards.new_zeros(batch, pad, rewards.shape[-1])], dim=1)
    terminated_p = th.cat([terminated, terminated.new_zeros(batch, pad)], dim=1)
    is_first_p = th.cat([is_first, is_first.new_ones(batch, pad)], dim=1)
    # values_p[:, k] is V(o_k); row 0 is never a bootstrap row.
    values_p = th.cat(
        [
            next_values.new_zeros(batch, 1, next_values.shape[-1]),
            next_values,
            next_values.new_zeros(batch, pad, next_values.shape[-1]),
        ],
        dim=1,
    )
    total = th.zeros_like(next_values)
    bootstrap = th.zeros_like(next_values)
    discount = th.ones(batch, transitions, dtype=next_values.dtype, device=next_values.device)
    running = th.ones_like(discount)
    for j in range(1, n_steps + 1):
        rows = slice(j, j + transitions)  # row t + j for every t
        step = running * (1.0 - is_first_p[:, rows])  # the chain really reaches row t + j
        total = total + (step * discount).unsqueeze(-1) * rewards_p[:, rows]
        discount = th.where(step > 0, discount * gamma, discount)
        alive = 1.0 - terminated_p[:, rows]
        candidate = (discount * alive).unsqueeze(-1) * values_p[:, rows]
        bootstrap = th.where(step.unsqueeze(-1) > 0, candidate, bootstrap)
        running = step * alive
    return total + bootstrap
