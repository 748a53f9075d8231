"""The soft critics' targets: Eq. 4's one-step target and its lambda-return along replay windows."""

import pytest
import torch as th

import sb3_clwpo.clwpo.clwpo as clwpo_module
from sb3_clwpo import CLWPO
from sb3_clwpo.common.soft_actor_critic import soft_lambda_target, soft_td_target
from tests.conftest import TINY_CLWPO, tiny_env


def test_lambda_target_by_hand() -> None:
    # One window of 4 transitions, one agent: s_3 is terminal, and transition 3 is not valid (a reset).
    rewards = th.tensor([[[1.0], [2.0], [3.0], [4.0]]])
    values = th.tensor([[[10.0], [20.0], [30.0], [40.0]]])  # V(s_{t+1})
    terminated = th.tensor([[0.0, 0.0, 1.0, 0.0]])
    valid = th.tensor([[[1.0], [1.0], [1.0], [0.0]]])
    gamma, lam = 0.9, 0.5
    y3 = 4.0 + gamma * 40.0  # the window's last transition: one step
    y2 = 3.0  # terminal: no bootstrap, whatever follows
    y1 = 2.0 + gamma * ((1 - lam) * 20.0 + lam * y2)
    y0 = 1.0 + gamma * ((1 - lam) * 10.0 + lam * y1)
    targets = soft_lambda_target(rewards, terminated, gamma, values, valid, lam)
    th.testing.assert_close(targets, th.tensor([[[y0], [y1], [y2], [y3]]]))


def test_lambda_target_stops_where_the_next_transition_is_not_real() -> None:
    # Transition 1 crosses a reset for agent 0 only: agent 0's return from transition 0 bootstraps at s_1.
    rewards = th.ones(1, 3, 2)
    values = th.full((1, 3, 2), 5.0)
    valid = th.tensor([[[1.0, 1.0], [0.0, 1.0], [1.0, 1.0]]])
    targets = soft_lambda_target(rewards, th.zeros(1, 3), 0.5, values, valid, 1.0)
    assert float(targets[0, 0, 0]) == pytest.approx(1.0 + 0.5 * 5.0)
    assert float(targets[0, 0, 1]) == pytest.approx(1.0 + 0.5 * (1.0 + 0.5 * (1.0 + 0.5 * 5.0)))


def test_lambda_zero_is_the_one_step_target() -> None:
    gen = th.Generator().manual_seed(0)
    rewards, values = th.randn(3, 6, 4, generator=gen), th.randn(3, 6, 4, generator=gen)
    terminated = (th.rand(3, 6, generator=gen) < 0.3).float()
    valid = (th.rand(3, 6, 4, generator=gen) < 0.7).float()
    one_step = soft_td_target(rewards.flatten(0, 1), terminated.flatten(), 0.99, values.flatten(0, 1))
    targets = soft_lambda_target(rewards, terminated, 0.99, values, valid, 0.0)
    th.testing.assert_close(targets.flatten(0, 1), one_step)


@pytest.mark.parametrize("critic_lambda", [0.0, 0.8])
def test_clwpo_trains_its_critics_on_the_window_targets(critic_lambda: float, monkeypatch: pytest.MonkeyPatch) -> None:
    model = CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "seed": 0, "critic_lambda": critic_lambda})
    model.learn(100)
    data = model.replay_buffer.sample(3, seq_len=6)
    seen: dict[str, th.Tensor] = {}

    def next_value(*args: object) -> th.Tensor:
        seen["value"] = th.randn(3 * 5, model.n_agents)
        return seen["value"]

    def critic_loss(head, q_function, state, actions, target_q, valid):  # type: ignore[no-untyped-def]
        seen["target"], seen["valid"] = target_q, valid
        return th.zeros((), requires_grad=True), th.zeros(())

    monkeypatch.setattr(clwpo_module, "soft_next_value", next_value)
    monkeypatch.setattr(clwpo_module, "soft_critic_loss", critic_loss)
    model._update(data)
    window = (3, 5, model.n_agents)
    rewards, terminated = data.rewards[:, 1:], data.terminated[:, 1:]
    expected = soft_lambda_target(
        rewards, terminated, model.gamma, seen["value"].view(window), seen["valid"].view(window), critic_lambda
    )
    th.testing.assert_close(seen["target"], expected.flatten(0, 1))


def test_critic_lambda_must_lie_in_the_unit_interval() -> None:
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"critic_lambda must be in \[0, 1\]"):
            CLWPO("CnnPolicy", tiny_env(), critic_lambda=bad)
