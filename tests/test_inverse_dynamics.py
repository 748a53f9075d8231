"""CLWPO's opt-in inverse-dynamics loss: hand-computed values, where its gradient goes, the switch, bad input."""

import math

import pytest
import torch as th

from sb3_clwpo import CLWPO
from sb3_clwpo.clwpo.inverse_dynamics import InverseDynamics, inverse_dynamics_loss
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from tests.conftest import TINY_CLWPO, tiny_env


def windows(actions: th.Tensor, is_first: th.Tensor, active: th.Tensor) -> MultiAgentSequenceSamples:
    b, t, n = active.shape
    zeros = th.zeros(b, t)
    return MultiAgentSequenceSamples(th.zeros(b, t, n, 1), actions, th.zeros(b, t, n), is_first, zeros, zeros, active)


class FixedLogits(InverseDynamics):
    """Predicts the same logits for every transition, so the loss can be computed by hand."""

    def __init__(self, logits: th.Tensor) -> None:
        super().__init__(n_agents=2, embed_dim=1, action_dim=logits.shape[-1])
        self.logits = logits

    def forward(self, embed: th.Tensor) -> th.Tensor:
        b, t, n, _ = embed.shape
        return self.logits.expand(b, t - 1, n, -1)


def test_discrete_loss_is_the_masked_cross_entropy_of_the_own_action() -> None:
    # One window of 3 rows, 2 agents: transition 0 -> 1 is valid, 1 -> 2 is not (row 2 starts an episode).
    logits = th.log(th.tensor([0.5, 0.3, 0.2]))
    model = FixedLogits(logits)
    actions = th.tensor([[[0, 0], [1, 2], [2, 0]]])  # row t + 1 holds a_t
    # Agent 1 does not act at row 0 (it has left): agent 0's a_0 = 1 is the only valid prediction.
    data = windows(actions, is_first=th.tensor([[1.0, 0.0, 1.0]]), active=th.tensor([[[1.0, 0.0], [1.0, 1.0], [1.0, 1.0]]]))
    loss = inverse_dynamics_loss(model, th.zeros(1, 3, 2, 1), data)
    assert loss.item() == pytest.approx(-math.log(0.3), rel=1e-5)
    # Both agents valid at 0 -> 1: the mean of -log 0.3 (agent 0, action 1) and -log 0.2 (agent 1, action 2).
    data = windows(actions, is_first=th.tensor([[1.0, 0.0, 1.0]]), active=th.ones(1, 3, 2))
    loss = inverse_dynamics_loss(model, th.zeros(1, 3, 2, 1), data)
    assert loss.item() == pytest.approx(-(math.log(0.3) + math.log(0.2)) / 2, rel=1e-5)


def test_box_loss_is_half_the_squared_error_on_the_scaled_action() -> None:
    model = FixedLogits(th.tensor([0.5, -0.5]))  # the prediction of a 2-d action
    actions = th.zeros(1, 2, 2, 2)
    actions[0, 1, 0] = th.tensor([1.0, 0.5])  # agent 0's a_0
    actions[0, 1, 1] = th.tensor([0.5, -0.5])  # agent 1's a_0, predicted exactly
    data = windows(actions, is_first=th.tensor([[1.0, 0.0]]), active=th.ones(1, 2, 2))
    loss = inverse_dynamics_loss(model, th.zeros(1, 2, 2, 1), data)
    assert loss.item() == pytest.approx((0.5 * (0.5**2 + 1.0**2) + 0.0) / 2, rel=1e-6)


def test_each_agents_loss_reads_only_its_own_embeddings() -> None:
    th.manual_seed(0)
    model = InverseDynamics(n_agents=3, embed_dim=4, action_dim=3, hidden_dim=8)
    embed = th.randn(2, 5, 3, 4, requires_grad=True)
    actions = th.randint(0, 3, (2, 5, 3))
    active = th.zeros(2, 5, 3)
    active[..., 0] = 1.0  # only agent 0 counts
    inverse_dynamics_loss(model, embed, windows(actions, th.zeros(2, 5), active)).backward()
    assert embed.grad is not None
    assert embed.grad[:, :, 0].abs().sum() > 0
    assert embed.grad[:, :, 1:].abs().sum() == 0
    # Both ends of each transition: every row of agent 0 but none beyond the window is read.
    assert bool((embed.grad[:, :, 0].abs().sum(-1) > 0).all())


def test_the_loss_trains_the_encoders_and_the_world_optimizer_holds_the_heads() -> None:
    model = CLWPO("CnnPolicy", tiny_env(), inverse_dynamics_weight=1.0, seed=0, **TINY_CLWPO)
    model.learn(80)  # past learning_starts: the buffer holds windows
    policy = model.policy
    assert policy.inverse is not None
    optimized = {id(p) for group in policy.world_model_optimizer.param_groups for p in group["params"]}
    assert all(id(p) in optimized for p in policy.inverse.parameters())
    data = model.replay_buffer.sample(4, seq_len=6)
    posterior, _ = model.posterior(data)
    policy.zero_grad()
    inverse_dynamics_loss(policy.inverse, posterior.embed, data).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.representation.encoder.parameters())
    # The GRU state is not an input (it is computed from a_t itself): the GRU, latents, heads of the policy get nothing.
    for module in (policy.representation.gru, policy.representation.local_head, policy.actor, policy.critic, policy.world):
        assert all(p.grad is None or p.grad.abs().sum() == 0 for p in module.parameters())


def test_weight_zero_builds_no_heads_and_keeps_the_state_dict() -> None:
    plain = CLWPO("CnnPolicy", tiny_env(), seed=0, **TINY_CLWPO)
    weighted = CLWPO("CnnPolicy", tiny_env(), inverse_dynamics_weight=0.5, seed=0, **TINY_CLWPO)
    assert plain.policy.inverse is None
    extra = set(weighted.policy.state_dict()) - set(plain.policy.state_dict())
    assert extra and all(key.startswith("inverse.") for key in extra)
    # Built last: every other network starts from the same weights as without the heads.
    for key, value in plain.policy.state_dict().items():
        th.testing.assert_close(weighted.policy.state_dict()[key], value)


def test_weighted_training_logs_the_loss_and_saves_and_loads(tmp_path) -> None:
    model = CLWPO("CnnPolicy", tiny_env(), inverse_dynamics_weight=1.0, seed=0, **TINY_CLWPO)
    model.learn(120)
    assert "world_model/inverse_dynamics" in model.logger.name_to_value
    model.save(tmp_path / "clwpo")
    loaded = CLWPO.load(tmp_path / "clwpo", env=tiny_env())
    assert loaded.inverse_dynamics_weight == 1.0 and loaded.policy.inverse is not None
    for key, value in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[key], value)


@pytest.mark.parametrize("weight", [-1.0, float("nan"), "1"])
def test_bad_weight_names_the_argument(weight) -> None:
    with pytest.raises(ValueError, match="inverse_dynamics_weight"):
        CLWPO("CnnPolicy", tiny_env(), inverse_dynamics_weight=weight, **TINY_CLWPO)


def test_the_policy_kwarg_cannot_override_the_argument() -> None:
    kwargs = {**TINY_CLWPO, "policy_kwargs": {**TINY_CLWPO["policy_kwargs"], "inverse_dynamics": True}}
    with pytest.raises(ValueError, match="inverse_dynamics_weight"):
        CLWPO("CnnPolicy", tiny_env(), **kwargs)
