"""Lambda-returns (Eq. 11-12, ``clwpo/lambda_return.py``) against hand values and an explicit loop over m-step returns."""

import pytest
import torch as th

from sb3_clwpo.clwpo.lambda_return import lambda_returns


def _leaf(*shape: int, low: float = -1.0, high: float = 1.0, seed: int = 0) -> th.Tensor:
    generator = th.Generator().manual_seed(seed)
    return (low + (high - low) * th.rand(*shape, generator=generator)).requires_grad_()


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
