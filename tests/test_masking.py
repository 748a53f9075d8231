import torch as th

from sb3_clwpo.common.masking import masked_mean


def test_masked_mean_counts_only_the_masked_entries() -> None:
    values = th.tensor([[1.0, 2.0], [3.0, 100.0]])
    mask = th.tensor([[1.0, 1.0], [1.0, 0.0]])
    # (1 + 2 + 3) / 3: the masked-out 100 is in neither the sum nor the count.
    assert th.isclose(masked_mean(values, mask), th.tensor(2.0))


def test_masked_mean_broadcasts_the_mask_and_is_zero_when_empty() -> None:
    values = th.arange(6.0).reshape(2, 3)
    row_mask = th.tensor([[0.0], [1.0]])
    # The mask broadcasts over the row, but its sum counts one entry per row: (3 + 4 + 5) / 1.
    assert th.isclose(masked_mean(values, row_mask), th.tensor(12.0))
    assert masked_mean(values, th.zeros(2, 3)) == 0.0


def test_masked_mean_passes_no_gradient_to_masked_entries() -> None:
    values = th.tensor([1.0, 2.0, 3.0], requires_grad=True)
    masked_mean(values, th.tensor([1.0, 0.0, 1.0])).backward()
    assert values.grad is not None
    assert th.allclose(values.grad, th.tensor([0.5, 0.0, 0.5]))
