"""Teammate errors (Eq. 8-9), the adaptive rollout length (Eq. 10) and the error tracker (``clwpo/adaptive_horizon.py``)."""

import math

import pytest
import torch as th

from sb3_clwpo.clwpo.adaptive_horizon import (
    TeammateErrorTracker,
    adaptive_rollout_length,
    continuous_teammate_error,
    discrete_teammate_error,
    fixed_rollout_length,
)


def _leaf(*shape: int, low: float = -1.0, high: float = 1.0, seed: int = 0) -> th.Tensor:
    generator = th.Generator().manual_seed(seed)
    return (low + (high - low) * th.rand(*shape, generator=generator)).requires_grad_()


# ----------------------------------------------------------------------- teammate errors (Eq. 8/9)


def test_discrete_teammate_error_hand_tv() -> None:
    policy = th.tensor([[0.7, 0.3], [0.4, 0.6]]).expand(2, 2, 2)  # pi_0, pi_1 in both samples
    model = th.empty(2, 2, 2, 2)
    model[:, 0, 0] = model[:, 1, 1] = th.tensor([1.0, 0.0])  # diagonal: garbage, must be ignored
    model[0, 0, 1] = th.tensor([0.1, 0.9])  # agent 0's model of agent 1: TV 0.5 * (0.3 + 0.3) = 0.3
    model[1, 0, 1] = th.tensor([0.4, 0.6])  # exact: TV 0
    model[0, 1, 0] = th.tensor([0.7, 0.3])  # agent 1's model of agent 0: exact
    model[1, 1, 0] = th.tensor([0.2, 0.8])  # TV 0.5 * (0.5 + 0.5) = 0.5
    errors = discrete_teammate_error(policy, model)
    th.testing.assert_close(errors, th.tensor([[0.0, 0.15], [0.25, 0.0]]))


def test_continuous_teammate_error_hand_huber() -> None:
    policy = th.tensor([[[0.0, 1.0], [0.5, -1.0]]])  # (B=1, n=2, d=2)
    model = th.full((1, 2, 2, 2), 100.0)  # diagonal garbage
    model[0, 0, 1] = th.tensor([1.0, -3.0])  # diff [0.5, -2]: 0.5 * 0.25 + (2 - 0.5) = 1.625
    model[0, 1, 0] = th.tensor([0.2, -2.0])  # diff [0.2, -3]: 0.5 * 0.04 + (3 - 0.5) = 2.52
    errors = continuous_teammate_error(policy, model)
    th.testing.assert_close(errors, th.tensor([[0.0, 1.625], [2.52, 0.0]]))


def test_teammate_error_shape_errors() -> None:
    with pytest.raises(ValueError, match="model_probs"):
        discrete_teammate_error(th.ones(2, 3, 4), th.ones(2, 3, 4))
    with pytest.raises(ValueError, match="policy_probs"):
        discrete_teammate_error(th.ones(3, 4), th.ones(3, 3, 4))
    with pytest.raises(ValueError, match="model_actions"):
        continuous_teammate_error(th.ones(2, 3, 1), th.ones(2, 3, 2, 1))


# ------------------------------------------------------------------- adaptive rollout length (Eq. 10)

EXAMPLE_ERRORS = th.tensor([[0.0, 0.1, 0.4], [0.2, 0.0, 0.2], [0.5, 0.05, 0.0]])


def test_adaptive_rollout_length_hand_example() -> None:
    # Row 0: ceil(5 * 0.1 / 0.4) = ceil(1.25) = 2; row 1: min = max -> 5; row 2: ceil(5 * 0.1) = 1.
    lengths = adaptive_rollout_length(EXAMPLE_ERRORS, k=5)
    assert lengths.dtype == th.long
    assert lengths.tolist() == [2, 5, 1]
    # The diagonal is excluded: a huge or NaN self-error changes nothing.
    with_diagonal = EXAMPLE_ERRORS + th.diag(th.tensor([9.0, float("nan"), 0.01]))
    assert adaptive_rollout_length(with_diagonal, k=5).tolist() == [2, 5, 1]


def test_printed_eq10_is_a_no_op() -> None:
    # As printed, k * ceil(min / max) rounds every ratio in (0, 1] up to 1 and gives k for every agent,
    # which is why adaptive_rollout_length puts k inside the ceiling.
    off_diagonal = ~th.eye(3, dtype=th.bool)
    rows = [EXAMPLE_ERRORS[i][off_diagonal[i]] for i in range(3)]
    printed = [5 * math.ceil(row.min().item() / row.max().item()) for row in rows]
    assert printed == [5, 5, 5]
    assert adaptive_rollout_length(EXAMPLE_ERRORS, k=5).tolist() != printed


def test_adaptive_rollout_length_edge_cases() -> None:
    assert adaptive_rollout_length(th.zeros(3, 3), k=4).tolist() == [4, 4, 4]  # perfect models
    assert adaptive_rollout_length(th.tensor([[0.0, 0.3], [0.01, 0.0]]), k=7).tolist() == [7, 7]  # one teammate
    # A ratio of exactly m / k up to fp32 rounding gives m: in fp32 7 * (0.3 / 0.7) = 3.0000002 must give 3, not 4.
    errors = th.tensor([[0.0, 0.3, 0.7], [0.1, 0.0, 0.1], [0.3, 0.3, 0.0]])
    assert adaptive_rollout_length(errors, k=7).tolist() == [3, 7, 7]
    assert fixed_rollout_length(3, 6).tolist() == [6, 6, 6]


def test_rollout_length_errors() -> None:
    with pytest.raises(ValueError, match="k must be"):
        adaptive_rollout_length(EXAMPLE_ERRORS, k=0)
    with pytest.raises(ValueError, match="square"):
        adaptive_rollout_length(th.zeros(2, 3), k=3)
    with pytest.raises(ValueError, match="square"):
        adaptive_rollout_length(th.zeros(1, 1), k=3)
    with pytest.raises(ValueError, match="k must be"):
        fixed_rollout_length(2, 0)


def test_teammate_error_tracker() -> None:
    tracker = TeammateErrorTracker(3, decay=0.9)
    th.testing.assert_close(tracker.errors, th.ones(3, 3) - th.eye(3))
    assert adaptive_rollout_length(tracker.errors, k=5).tolist() == [5, 5, 5]
    first = th.tensor([[7.0, 1.0, 2.0], [3.0, 0.0, 4.0], [5.0, 6.0, 0.0]])  # the 7 on the diagonal is ignored
    th.testing.assert_close(tracker.update(first), first - th.diag(th.tensor([7.0, 0.0, 0.0])))
    second = th.tensor([[0.0, 11.0, 2.0], [3.0, 0.0, 14.0], [5.0, 6.0, 0.0]])
    # 0.9 * old + 0.1 * new: [0, 0.9 + 1.1, 2], [3, 0, 3.6 + 1.4], [5, 6, 0]
    smoothed = tracker.update(second)
    th.testing.assert_close(smoothed, th.tensor([[0.0, 2.0, 2.0], [3.0, 0.0, 5.0], [5.0, 6.0, 0.0]]))
    smoothed[0, 1] = -1.0  # the returned matrix and the property are copies
    assert tracker.errors[0, 1].item() == pytest.approx(2.0)

    restored = TeammateErrorTracker(3, decay=0.5)
    restored.load_state_dict(tracker.state_dict())
    assert restored.decay == 0.9 and restored.n_updates == 2
    th.testing.assert_close(restored.errors, tracker.errors)
    th.testing.assert_close(restored.update(second), tracker.update(second))


def test_teammate_error_tracker_errors() -> None:
    with pytest.raises(ValueError, match="decay"):
        TeammateErrorTracker(3, decay=1.0)
    with pytest.raises(ValueError, match="decay"):
        TeammateErrorTracker(3, decay=-0.1)
    with pytest.raises(ValueError, match="n_agents"):
        TeammateErrorTracker(1)
    tracker = TeammateErrorTracker(2)
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        tracker.update(th.zeros(3, 3))
    with pytest.raises(ValueError, match="finite"):
        tracker.update(th.tensor([[0.0, float("nan")], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="agents"):
        TeammateErrorTracker(3).load_state_dict(tracker.state_dict())
