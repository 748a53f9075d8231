"""n-step soft TD targets on windows (``common/n_step.py``) against hand values and the one-step target of Eq. 4."""

import pytest
import torch as th

from sb3_clwpo.common.n_step import n_step_td_target
from sb3_clwpo.common.soft_actor_critic import soft_td_target

# One window of 5 rows, one agent: rewards r_k stored with row k, V(o_k) for rows 1..4.
REWARDS = th.tensor([[[0.0], [1.0], [2.0], [3.0], [4.0]]])
VALUES = th.tensor([[[10.0], [20.0], [30.0], [40.0]]])  # V(o_1) .. V(o_4)
NONE = th.zeros(1, 5)


def _target(n_steps: int, terminated: th.Tensor = NONE, is_first: th.Tensor = NONE, gamma: float = 0.5) -> th.Tensor:
    return n_step_td_target(REWARDS, terminated, is_first, VALUES, gamma, n_steps)[0, :, 0]


def test_one_step_is_eq4() -> None:
    generator = th.Generator().manual_seed(0)
    rewards, values = th.randn(3, 6, 2, generator=generator), th.randn(3, 5, 2, generator=generator)
    terminated = (th.rand(3, 6, generator=generator) < 0.3).float()
    is_first = th.zeros(3, 6)
    target = n_step_td_target(rewards, terminated, is_first, values, 0.9, 1)
    expected = soft_td_target(rewards[:, 1:].flatten(0, 1), terminated[:, 1:].flatten(), 0.9, values.flatten(0, 1))
    th.testing.assert_close(target.flatten(0, 1), expected)


def test_hand_values_inside_the_window() -> None:
    # n = 2, gamma 0.5: y_t = r_{t+1} + 0.5 r_{t+2} + 0.25 V(o_{t+2}); the last transition has one row left.
    # y_0 = 1 + 1 + 0.25 * 20 = 7; y_1 = 2 + 1.5 + 7.5 = 11; y_2 = 3 + 2 + 10 = 15; y_3 = 4 + 0.5 * 40 = 24
    th.testing.assert_close(_target(2), th.tensor([7.0, 11.0, 15.0, 24.0]))
    # n = 10 reaches the end of the window from every row: y_0 = 1 + 1 + 0.75 + 0.5 + 0.0625 * 40 = 5.75
    th.testing.assert_close(_target(10)[0], th.tensor(5.75))


def test_stops_at_a_terminal_row() -> None:
    terminated = th.tensor([[0.0, 0.0, 1.0, 0.0, 0.0]])  # o_2 is terminal
    # y_0 = 1 + 0.5 * 2 (no bootstrap after o_2) = 2; y_1 = 2 (terminal at once)
    target = _target(3, terminated=terminated)
    th.testing.assert_close(target[:2], th.tensor([2.0, 2.0]))


def test_bootstraps_before_a_new_episode() -> None:
    # Row 3 starts a new episode: the one before ended by a time limit at o_2, which bootstraps.
    is_first = th.tensor([[0.0, 0.0, 0.0, 1.0, 0.0]])
    target = _target(3, is_first=is_first)
    # y_0 = 1 + 0.5 * 2 + 0.25 * V(o_2) = 2 + 5 = 7; y_1 = 2 + 0.5 * V(o_2) = 12
    th.testing.assert_close(target[:2], th.tensor([7.0, 12.0]))
    # y_3 starts in the new episode: 4 + 0.5 * 40 = 24 (y_2 is not a transition; the caller masks it)
    th.testing.assert_close(target[3], th.tensor(24.0))


def test_rejects_zero_steps() -> None:
    with pytest.raises(ValueError, match="n_steps must be >= 1"):
        _target(0)
