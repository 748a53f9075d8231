"""The CVB terms of Eq. 7 (``clwpo/cvb.py``) and the variance hinge, against hand values and ``torch.distributions``."""

import math

import pytest
import torch as th
import torch.nn.functional as F
from torch.distributions import Normal, kl_divergence

from sb3_clwpo.clwpo.cvb import balanced_kl, gaussian_kl, info_nce, standard_normal_kl, variance_hinge


def _leaf(*shape: int, low: float = -1.0, high: float = 1.0, seed: int = 0) -> th.Tensor:
    generator = th.Generator().manual_seed(seed)
    return (low + (high - low) * th.rand(*shape, generator=generator)).requires_grad_()


# --------------------------------------------------------------------------------------------- CVB (Eq. 7)


def test_gaussian_kl_matches_torch_distributions() -> None:
    mean_q, mean_p = _leaf(3, 4, 5, seed=1), _leaf(3, 4, 5, seed=2)
    std_q, std_p = _leaf(3, 4, 5, low=0.2, high=2.0, seed=3), _leaf(3, 4, 5, low=0.2, high=2.0, seed=4)
    expected = kl_divergence(Normal(mean_q, std_q), Normal(mean_p, std_p)).sum(-1)
    result = gaussian_kl(mean_q, std_q, mean_p, std_p)
    assert result.shape == (3, 4)
    th.testing.assert_close(result, expected)


def test_gaussian_kl_hand_value_and_zero() -> None:
    # KL(N(1, 0.5^2) || N(0, 1)) = ln(1 / 0.5) + (0.25 + 1) / 2 - 1/2 = ln 2 + 0.125
    result = gaussian_kl(th.tensor([1.0]), th.tensor([0.5]), th.tensor([0.0]), th.tensor([1.0]))
    assert result.shape == ()
    assert result.item() == pytest.approx(0.8181471805599453, rel=1e-6)
    mean, std = th.tensor([[0.3, -2.0]]), th.tensor([[0.7, 1.5]])
    assert gaussian_kl(mean, std, mean, std).abs().max().item() < 1e-6


def test_standard_normal_kl_is_gaussian_kl_to_unit() -> None:
    mean, std = _leaf(6, 3, seed=5), _leaf(6, 3, low=0.3, high=1.5, seed=6)
    expected = gaussian_kl(mean, std, th.zeros(6, 3), th.ones(6, 3))
    th.testing.assert_close(standard_normal_kl(mean, std), expected)


def test_kl_inputs_are_computed_in_fp32() -> None:
    mean, std = th.tensor([[1.0, 0.5]], dtype=th.bfloat16), th.tensor([[0.5, 2.0]], dtype=th.bfloat16)
    assert standard_normal_kl(mean, std).dtype == th.float32
    assert balanced_kl(mean, std, mean, std * 2).dtype == th.float32


def test_balanced_kl_value_and_free_nats() -> None:
    mean_q, std_q = th.tensor([[2.0, -1.0]]), th.tensor([[0.5, 0.8]])
    mean_p, std_p = th.tensor([[0.0, 0.0]]), th.tensor([[1.0, 1.0]])
    kl = gaussian_kl(mean_q, std_q, mean_p, std_p)
    assert kl.item() > 1.0  # above the free nats, so both terms equal the KL
    th.testing.assert_close(balanced_kl(mean_q, std_q, mean_p, std_p, balance=0.8, free_nats=1.0), kl)
    # A tiny KL is clipped to exactly free_nats.
    tiny = balanced_kl(mean_p + 1e-3, std_p, mean_p, std_p, balance=0.8, free_nats=1.0)
    assert tiny.item() == 1.0
    assert balanced_kl(mean_q, std_q, mean_p, std_p, free_nats=0.0).item() == pytest.approx(kl.item())


@pytest.mark.parametrize("balance", [1.0, 0.0])
def test_balanced_kl_gradient_routing(balance: float) -> None:
    mean_q, std_q = _leaf(4, 3, seed=7), _leaf(4, 3, low=0.3, high=0.6, seed=8)
    mean_p, std_p = _leaf(4, 3, low=2.0, high=3.0, seed=9), _leaf(4, 3, low=1.0, high=2.0, seed=10)
    loss = balanced_kl(mean_q, std_q, mean_p, std_p, balance=balance, free_nats=0.1)
    assert bool((gaussian_kl(mean_q, std_q, mean_p, std_p) > 0.1).all())  # free nats do not block gradients
    loss.mean().backward()
    trained, frozen = ((mean_p, std_p), (mean_q, std_q)) if balance == 1.0 else ((mean_q, std_q), (mean_p, std_p))
    for tensor in trained:
        assert tensor.grad is not None and bool((tensor.grad != 0).all())
    for tensor in frozen:
        assert tensor.grad is None or bool((tensor.grad == 0).all())


def test_balanced_kl_errors() -> None:
    ones = th.ones(1, 2)
    with pytest.raises(ValueError, match="balance"):
        balanced_kl(ones, ones, ones, ones, balance=1.5)
    with pytest.raises(ValueError, match="balance"):
        balanced_kl(ones, ones, ones, ones, balance=-0.1)
    with pytest.raises(ValueError, match="free_nats"):
        balanced_kl(ones, ones, ones, ones, free_nats=-1.0)


def test_info_nce_hand_computation() -> None:
    # Unit rows, scaled anchors (normalised inside). With temperature 0.5 the logits are 2 * cosine:
    # row 0: [2 * 0.6, 2 * 0.28] = [1.2, 0.56]        (diagonal largest: correct)
    # row 1: [2 * 0.96, 2 * 0.8] = [1.92, 1.6]        (off-diagonal largest: wrong)
    anchors = th.tensor([[1.0, 0.0], [0.8, 0.6]]) * th.tensor([[3.0], [0.5]])
    candidates = th.tensor([[0.6, 0.8], [0.28, 0.96]])
    loss, accuracy = info_nce(anchors, candidates, temperature=0.5, center=False)
    row_0 = -(1.2 - math.log(math.exp(1.2) + math.exp(0.56)))
    row_1 = -(1.6 - math.log(math.exp(1.92) + math.exp(1.6)))
    assert loss.item() == pytest.approx((row_0 + row_1) / 2, rel=1e-5)
    assert accuracy.item() == 0.5
    # The softmax runs over candidates (observations) for a fixed anchor (latent), not over anchors:
    column_0 = -(1.2 - math.log(math.exp(1.2) + math.exp(1.92)))
    column_1 = -(1.6 - math.log(math.exp(0.56) + math.exp(1.6)))
    assert abs((column_0 + column_1) / 2 - (row_0 + row_1) / 2) > 0.05
    # Accuracy counts rows: here both rows are right (0.6 > 0, 0.96 > 0.936) but column 0 is not (0.936 > 0.6).
    anchors, candidates = th.tensor([[1.0, 0.0], [0.28, 0.96]]), th.tensor([[0.6, 0.8], [0.0, 1.0]])
    loss, accuracy = info_nce(anchors, candidates, temperature=1.0, center=False)
    assert accuracy.item() == 1.0
    expected = (math.log(1 + math.exp(-0.6)) + math.log(1 + math.exp(-0.024))) / 2
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_info_nce_centres_on_the_batch_mean() -> None:
    # Two latents and two observations that differ only around a large shared offset, as frames of one
    # task do. Centred: a = (+-0.5, -+0.5), c likewise, so the cosines are +-1 and the logits [[1, -1], [-1, 1]].
    anchors = th.tensor([[6.0, 5.0], [5.0, 6.0]])
    candidates = th.tensor([[10.0, 9.0], [9.0, 10.0]])
    loss, accuracy = info_nce(anchors, candidates, temperature=1.0)
    assert loss.item() == pytest.approx(math.log(1 + math.exp(-2.0)), rel=1e-5)
    assert accuracy.item() == 1.0
    # Uncentred, every cosine is about 0.99 and the loss is stuck near ln 2 (chance for N = 2).
    uncentred, _ = info_nce(anchors, candidates, temperature=1.0, center=False)

    def cos(u: th.Tensor, v: th.Tensor) -> float:
        return float(u @ v / (u.norm() * v.norm()))

    row_0 = math.log(1 + math.exp(cos(anchors[0], candidates[1]) - cos(anchors[0], candidates[0])))
    row_1 = math.log(1 + math.exp(cos(anchors[1], candidates[0]) - cos(anchors[1], candidates[1])))
    assert uncentred.item() == pytest.approx((row_0 + row_1) / 2, rel=1e-5)
    assert uncentred.item() > math.log(2) - 0.02


def test_info_nce_aligned_and_shuffled() -> None:
    anchors = th.eye(4, 6) * 2.0 + 0.01  # distinct directions
    loss, accuracy = info_nce(anchors, anchors.clone(), temperature=0.01)
    assert accuracy.item() == 1.0
    assert loss.item() < 1e-6
    derangement = th.tensor([1, 2, 3, 0])
    shuffled_loss, shuffled_accuracy = info_nce(anchors, anchors[derangement], temperature=0.01)
    assert shuffled_accuracy.item() < 1.0
    assert shuffled_loss.item() > 1.0


def test_info_nce_positives_on_diagonal_and_gradients() -> None:
    anchors, candidates = _leaf(5, 3, seed=11), _leaf(5, 3, seed=12)
    loss, accuracy = info_nce(anchors, candidates)
    permuted, _ = info_nce(anchors, candidates[th.tensor([4, 0, 1, 2, 3])])
    assert abs(loss.item() - permuted.item()) > 1e-3
    assert not accuracy.requires_grad
    loss.backward()
    assert anchors.grad is not None and candidates.grad is not None
    assert bool(anchors.grad.abs().sum() > 0) and bool(candidates.grad.abs().sum() > 0)


def test_info_nce_fp32_under_bf16_autocast() -> None:
    anchors, candidates = _leaf(16, 8, seed=13).detach(), _leaf(16, 8, seed=14).detach()
    centred = anchors - anchors.mean(0), candidates - candidates.mean(0)
    logits = F.normalize(centred[0], dim=-1) @ F.normalize(centred[1], dim=-1).T / 0.05  # fp32 reference
    expected = F.cross_entropy(logits, th.arange(16))
    with th.autocast(device_type="cpu", dtype=th.bfloat16):
        loss, _ = info_nce(anchors, candidates, temperature=0.05)
        bf16_loss, _ = info_nce(anchors.bfloat16(), candidates, temperature=0.05)
    # Autocast is off inside: the fp32 result is reproduced exactly, not with a bf16 matmul's rounding.
    assert loss.dtype == bf16_loss.dtype == th.float32
    th.testing.assert_close(loss, expected, rtol=1e-6, atol=1e-6)


def test_info_nce_errors() -> None:
    with pytest.raises(ValueError, match="same shape"):
        info_nce(th.ones(3, 2), th.ones(3, 4))
    with pytest.raises(ValueError, match="same shape"):
        info_nce(th.ones(3), th.ones(3))
    with pytest.raises(ValueError, match="N >= 2"):
        info_nce(th.ones(1, 2), th.ones(1, 2))
    with pytest.raises(ValueError, match="temperature"):
        info_nce(th.eye(2), th.eye(2), temperature=0.0)


# ------------------------------------------------------------------------------------- the variance hinge


def test_variance_hinge_hand_values_and_gradient() -> None:
    x = th.tensor([[0.0, 0.0], [2.0, 0.2]], requires_grad=True)
    # Unbiased variances over the two rows: 2 and 0.02; std sqrt(var + 1e-4).
    std = [math.sqrt(2.0 + 1e-4), math.sqrt(0.02 + 1e-4)]
    assert variance_hinge(x).item() == pytest.approx(max(0.0, 1 - std[0]) + (1 - std[1]), rel=1e-5)
    assert variance_hinge(x, target_std=2.0).item() == pytest.approx((2 - std[0]) + (2 - std[1]), rel=1e-5)
    variance_hinge(x).backward()
    assert x.grad is not None
    th.testing.assert_close(x.grad[:, 0], th.zeros(2))  # dimension 0 already varies enough: no push
    # d(-std)/dx = -(x - mean) / ((N - 1) std): pushes the two rows of dimension 1 apart.
    expected = -th.tensor([-0.1, 0.1]) / std[1]
    th.testing.assert_close(x.grad[:, 1], expected, rtol=1e-4, atol=1e-6)


def test_variance_hinge_errors() -> None:
    with pytest.raises(ValueError, match="N >= 2"):
        variance_hinge(th.zeros(1, 3))
    with pytest.raises(ValueError, match="target_std"):
        variance_hinge(th.zeros(4, 3), target_std=0.0)
