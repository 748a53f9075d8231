"""Tests for the CLWPO math: CVB terms (Eq. 7), teammate errors and adaptive horizons (Eq. 8-10), lambda-returns (Eq. 11-12).

Every expected value is either written out by hand or computed by an independent implementation
(``torch.distributions``, an explicit loop over ``m``-step returns).
"""

import math

import pytest
import torch as th
import torch.nn.functional as F
from torch.distributions import Normal, kl_divergence

from sb3_clwpo.clwpo.adaptive_horizon import (
    TeammateErrorTracker,
    adaptive_rollout_length,
    continuous_teammate_error,
    discrete_teammate_error,
    fixed_rollout_length,
)
from sb3_clwpo.clwpo.cvb import balanced_kl, gaussian_kl, info_nce, standard_normal_kl, variance_hinge
from sb3_clwpo.clwpo.imagination import imagination_entropy_weight
from sb3_clwpo.clwpo.lambda_return import lambda_returns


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


# --------------------------------------------------------------------------- lambda-returns (Eq. 11/12)

REWARDS = th.tensor([1.0, 2.0, 3.0])  # r_1, r_2, r_3
VALUES = th.tensor([10.0, 20.0, 30.0, 40.0])  # v(s_0) .. v(s_3)


def test_lambda_returns_hand_values() -> None:
    ones = th.ones(3)
    # lam = 1: discounted return bootstrapped at h = 3, gamma = 0.5:
    # G_2 = 3 + 0.5 * 40 = 23, G_1 = 2 + 0.5 * 23 = 13.5, G_0 = 1 + 0.5 * 13.5 = 7.75
    returns, mask = lambda_returns(REWARDS, VALUES, ones, gamma=0.5, lam=1.0)
    th.testing.assert_close(returns, th.tensor([7.75, 13.5, 23.0]))
    th.testing.assert_close(mask, th.ones(3))
    # lam = 0: one-step TD targets r_{tau+1} + gamma v(s_{tau+1}): 1 + 10, 2 + 15, 3 + 20
    returns, _ = lambda_returns(REWARDS, VALUES, ones, gamma=0.5, lam=0.0)
    th.testing.assert_close(returns, th.tensor([11.0, 17.0, 23.0]))
    # continues c_2 = 0: s_2 is terminal, nothing after it counts. G_1 = 2, G_0 = 1 + 0.5 * 2 = 2.
    returns, _ = lambda_returns(REWARDS, VALUES, th.tensor([1.0, 0.0, 1.0]), gamma=0.5, lam=1.0)
    th.testing.assert_close(returns, th.tensor([2.0, 2.0, 23.0]))
    returns, _ = lambda_returns(REWARDS, VALUES, th.tensor([0.0, 1.0, 1.0]), gamma=0.5, lam=0.5)
    assert returns[0].item() == 1.0


def _m_step_return(rewards: th.Tensor, values: th.Tensor, continues: th.Tensor, gamma: float, tau: int, m: int) -> th.Tensor:
    """V^m(s_tau) = sum_{n<m} gamma^n (prod_{i<=n} c) r_{tau+n+1} + gamma^m (prod_{i<m} c) v(s_{tau+m})."""
    total, discount = th.zeros_like(values[0]), th.ones_like(values[0])
    for n in range(m):
        total = total + discount * rewards[tau + n]
        discount = discount * gamma * continues[tau + n]
    return total + discount * values[tau + m]


def test_lambda_returns_match_weighted_m_step_returns() -> None:
    horizon, gamma, lam = 3, 0.9, 0.5
    rewards, values = _leaf(horizon, 4, 2, seed=20), _leaf(horizon + 1, 4, 2, seed=21)
    continues = _leaf(horizon, 4, 2, low=0.5, high=1.0, seed=22)
    horizons = th.tensor([2, 3])  # per agent
    returns, mask = lambda_returns(rewards, values, continues, gamma, lam, horizons)
    expected, expected_mask = th.zeros(horizon, 4, 2), th.zeros(horizon, 4, 2)
    for agent, h in enumerate(horizons.tolist()):
        r, v, c = rewards[..., agent], values[..., agent], continues[..., agent]
        for tau in range(h):
            steps = h - tau  # the longest return from s_tau within the horizon
            weighted = sum((1 - lam) * lam ** (m - 1) * _m_step_return(r, v, c, gamma, tau, m) for m in range(1, steps))
            expected[tau, :, agent] = weighted + lam ** (steps - 1) * _m_step_return(r, v, c, gamma, tau, steps)
            expected_mask[tau, :, agent] = 1.0
    th.testing.assert_close(returns, expected)
    th.testing.assert_close(mask, expected_mask)


def test_lambda_returns_per_agent_horizons() -> None:
    # Batch (B=1, n_agents=2), both agents see the same trajectory; horizons h = [1, 3], lam = 1.
    rewards, continues = REWARDS.view(3, 1, 1).repeat(1, 1, 2), th.ones(3, 1, 2)
    values = VALUES.view(4, 1, 1).repeat(1, 1, 2)
    # Beyond agent 0's horizon (steps >= 1, states after its bootstrap state s_1) a diverged imagination
    # may hold NaN: it must reach neither the returns nor, as 0 * NaN, the gradients.
    rewards[1:, 0, 0] = continues[1:, 0, 0] = values[2:, 0, 0] = float("nan")
    for tensor in (rewards, values, continues):
        tensor.requires_grad_()
    returns, mask = lambda_returns(rewards, values, continues, 0.5, 1.0, th.tensor([1, 3]))
    returns.sum().backward()
    for tensor in (rewards, values, continues):
        assert tensor.grad is not None and bool(th.isfinite(tensor.grad).all())
    # Agent 0 bootstraps at s_1: G_0 = 1 + 0.5 * 20 = 11. Agent 1 as in the lam = 1 hand example.
    th.testing.assert_close(returns[:, 0].detach(), th.tensor([[11.0, 7.75], [0.0, 13.5], [0.0, 23.0]]))
    th.testing.assert_close(mask[:, 0], th.tensor([[1.0, 1.0], [0.0, 1.0], [0.0, 1.0]]))
    # h = 2 bootstraps at s_2: G_1 = 2 + 0.5 * 30 = 17, G_0 = 1 + 0.5 * 17 = 9.5
    returns, mask = lambda_returns(REWARDS, VALUES, th.ones(3), 0.5, 1.0, th.tensor(2))
    th.testing.assert_close(returns, th.tensor([9.5, 17.0, 0.0]))
    th.testing.assert_close(mask, th.tensor([1.0, 1.0, 0.0]))


def test_lambda_returns_gradients() -> None:
    rewards, values = _leaf(3, 2, seed=30), _leaf(4, 2, seed=31)
    continues = _leaf(3, 2, low=0.5, high=1.0, seed=32)
    returns, _ = lambda_returns(rewards.bfloat16(), values, continues, 0.9, 0.7, th.tensor([1, 3]))
    assert returns.dtype == th.float32
    returns.sum().backward()
    assert rewards.grad is not None and values.grad is not None and continues.grad is not None
    # Agent 1 (h = 3) uses every reward, continue and value but v(s_0); agent 0 (h = 1) only r_1, c_1, v(s_1).
    assert bool((rewards.grad[:, 1] != 0).all()) and bool((continues.grad[:, 1] != 0).all())
    assert bool((values.grad[1:, 1] != 0).all()) and values.grad[0].abs().sum().item() == 0.0
    assert rewards.grad[0, 0].item() != 0 and continues.grad[0, 0].item() != 0 and values.grad[1, 0].item() != 0
    assert rewards.grad[1:, 0].abs().sum().item() == 0.0 and values.grad[2:, 0].abs().sum().item() == 0.0


def test_lambda_returns_errors() -> None:
    ones = th.ones(3, 2)
    values = th.ones(4, 2)
    with pytest.raises(ValueError, match="continues"):
        lambda_returns(ones, values, th.ones(3, 3), 0.9, 0.9)
    with pytest.raises(ValueError, match="values"):
        lambda_returns(ones, th.ones(3, 2), ones, 0.9, 0.9)
    with pytest.raises(ValueError, match=r"\[1, H"):
        lambda_returns(ones, values, ones, 0.9, 0.9, th.tensor([0, 3]))
    with pytest.raises(ValueError, match=r"\[1, H"):
        lambda_returns(ones, values, ones, 0.9, 0.9, th.tensor([4, 3]))
    with pytest.raises(ValueError, match="integers"):
        lambda_returns(ones, values, ones, 0.9, 0.9, th.tensor([1.0, 3.0]))
    with pytest.raises(ValueError, match="broadcast"):
        lambda_returns(ones, values, ones, 0.9, 0.9, th.tensor([1, 2, 3]))
    with pytest.raises(ValueError, match="broadcast"):
        lambda_returns(ones, values, ones, 0.9, 0.9, th.ones(2, 2, dtype=th.long))
    with pytest.raises(ValueError, match="gamma"):
        lambda_returns(ones, values, ones, 1.5, 0.9)
    with pytest.raises(ValueError, match="lam"):
        lambda_returns(ones, values, ones, 0.9, -0.1)


@pytest.mark.parametrize(("model_free_weight", "share"), [(1.0, 0.0), (0.0, 1.0), (0.25, 0.75), (2.0, 0.0)])
def test_actor_entropy_weight_is_counted_once(model_free_weight: float, share: float) -> None:
    # MASAC's term brings model_free_weight * alpha of entropy weight, imagination the rest up to alpha.
    alpha = th.tensor([0.5, 0.2])
    weight = imagination_entropy_weight(alpha, model_free_weight)
    th.testing.assert_close(weight, alpha * share)
    if model_free_weight <= 1.0:
        th.testing.assert_close(model_free_weight * alpha + weight, alpha)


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
