"""The imagination actor loss (Eq. 11) with normalised returns, and the percentile return scale."""

import pytest
import torch as th

from sb3_clwpo.clwpo.imagination import Imagination, imagination_actor_loss, imagination_entropy_weight
from sb3_clwpo.clwpo.return_normalization import ReturnNormalizer


def test_actor_loss_hand_value_and_gradient_through_the_returns() -> None:
    returns = th.tensor([[[2.0, 4.0]]], requires_grad=True)  # (H=1, N=1, n=2)
    imagination = Imagination(
        features=th.zeros(2, 1, 2, 2, 3),
        returns=returns,
        mask=th.ones(1, 1, 2),
        weights=th.tensor([[[1.0, 0.5]]]),
        entropy=th.tensor([[[0.3, 0.4]]]),
        agents=th.tensor([[0, 1]]),
    )
    loss = imagination_actor_loss(imagination, th.tensor([0.1, 0.2]), return_scale=2.0)
    # -(w (R / S + alpha H)) summed, over the 2 masked entries.
    assert loss.item() == pytest.approx(-((1.0 + 0.1 * 0.3) + 0.5 * (2.0 + 0.2 * 0.4)) / 2, rel=1e-6)
    loss.backward()
    assert returns.grad is not None
    th.testing.assert_close(returns.grad, th.tensor([[[-1.0, -0.5]]]) / (2.0 * 2))


def test_return_scale_is_the_smoothed_percentile_range_and_never_below_one() -> None:
    normalizer = ReturnNormalizer(decay=0.5)
    assert normalizer.scale == 1.0
    # 0..100: the 5th and 95th percentiles are 5 and 95.
    assert normalizer.update(th.linspace(0.0, 100.0, 101)) == pytest.approx(90.0, rel=1e-5)
    # The first update replaced the initial range; the second averages: 0.5 * 90 + 0.5 * 9.
    assert normalizer.update(th.linspace(0.0, 10.0, 101)) == pytest.approx(49.5, rel=1e-5)
    assert normalizer.n_updates == 2
    small = ReturnNormalizer()
    assert small.update(th.linspace(0.0, 0.1, 101)) == 1.0  # small returns are not scaled up
    assert small.range == pytest.approx(0.09, rel=1e-4)


def test_return_scale_reads_only_masked_returns() -> None:
    returns = th.stack([th.linspace(0.0, 100.0, 101), th.full((101,), 1e6)])
    mask = th.tensor([[1.0], [0.0]])
    assert ReturnNormalizer().update(returns, mask) == pytest.approx(90.0, rel=1e-5)
    assert ReturnNormalizer().update(returns, th.zeros(2, 1)) == 1.0  # nothing counted: the scale stays


def test_return_normalizer_bad_arguments() -> None:
    with pytest.raises(ValueError, match="decay"):
        ReturnNormalizer(decay=1.0)
    with pytest.raises(ValueError, match="percentiles"):
        ReturnNormalizer(low=95.0, high=5.0)
    with pytest.raises(ValueError, match="limit"):
        ReturnNormalizer(limit=0.0)


@pytest.mark.parametrize(("model_free_weight", "share"), [(1.0, 0.0), (0.0, 1.0), (0.25, 0.75), (2.0, 0.0)])
def test_actor_entropy_weight_is_counted_once(model_free_weight: float, share: float) -> None:
    # MASAC's term brings model_free_weight * alpha of entropy weight, imagination the rest up to alpha.
    alpha = th.tensor([0.5, 0.2])
    weight = imagination_entropy_weight(alpha, model_free_weight)
    th.testing.assert_close(weight, alpha * share)
    if model_free_weight <= 1.0:
        th.testing.assert_close(model_free_weight * alpha + weight, alpha)
