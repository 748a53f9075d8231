"""Teammate models (Eq. 8-9): one model of each teammate for all agents, its loss, its errors, old saves."""

import itertools

import pytest
import torch as th
import torch.nn.functional as F

from sb3_clwpo import CLWPO
from sb3_clwpo.clwpo.teammate_models import teammate_errors, teammate_loss
from tests.conftest import TINY_CLWPO, tiny_env


def _model(continuous: bool = False) -> CLWPO:
    # fp32 on every CPU: the references below are written in fp32, while "auto" runs bf16 on CPUs that have it.
    return CLWPO("CnnPolicy", tiny_env(continuous=continuous), **{**TINY_CLWPO, "seed": 0, "mixed_precision": False})


def _features(model: CLWPO, rows: int = 6) -> th.Tensor:
    return th.randn(rows, model.n_agents, model.policy.representation.feature_dim, generator=th.Generator().manual_seed(1))


def test_one_network_per_teammate() -> None:
    model = _model()
    policy, n = model.policy, model.n_agents
    assert all(layer.weight.shape[0] == n for layer in policy.teammates if hasattr(layer, "n_agents"))
    features = _features(model)
    # Every agent reads the same model of j: the pairwise call repeats the per-teammate one along agent i.
    per_mate = policy.teammate_params(features)
    pairwise = policy.teammate_params(features.unsqueeze(-3).expand(-1, n, -1, -1))
    assert per_mate.shape == (6, n, 3) and pairwise.shape == (6, n, n, 3)
    th.testing.assert_close(pairwise, per_mate.unsqueeze(1).expand_as(pairwise))


@pytest.mark.parametrize("continuous", [False, True])
def test_loss_averages_the_valid_pairs(continuous: bool) -> None:
    model = _model(continuous)
    policy, n = model.policy, model.n_agents
    features = _features(model)
    generator = th.Generator().manual_seed(2)
    continuous_actions = th.rand(6, n, 1, generator=generator) * 2 - 1
    actions = continuous_actions if continuous else th.randint(0, 3, (6, n), generator=generator)
    valid = th.ones(6, n)
    valid[0, 1] = valid[3, 4] = valid[3, 2] = 0.0  # agents that have left
    valid[5] = 0.0  # a transition across a reset
    valid[4, 1:] = 0.0  # one agent left in the row: no pair
    loss, params = teammate_loss(policy, features, actions, valid)
    # Eq. 8 / Eq. 9 written out pair by pair: agent i's model of j is network j.
    terms = []
    for row, i, j in itertools.product(range(6), range(n), range(n)):
        if i != j and valid[row, i] and valid[row, j]:
            if continuous:
                terms.append(F.smooth_l1_loss(th.tanh(params[row, j, :1]), actions[row, j].float(), reduction="sum"))
            else:
                terms.append(-F.log_softmax(params[row, j], -1)[actions[row, j]])
    th.testing.assert_close(loss, th.stack(terms).mean())
    loss.backward()
    assert all(p.grad is not None for p in policy.teammates.parameters())


def test_errors_are_per_teammate() -> None:
    model = _model()
    policy, n = model.policy, model.n_agents
    features = _features(model)
    params = policy.teammate_params(features)
    errors = teammate_errors(policy, features, params)
    expected = 0.5 * (F.softmax(policy.actor(features), -1) - F.softmax(params, -1)).abs().sum(-1).mean(0)  # (n,)
    th.testing.assert_close(errors, expected.expand(n, n) * (1 - th.eye(n)))


def test_loads_a_model_with_one_model_per_pair() -> None:
    # 0.2.0a0 saved n^2 teammate networks, agent i's model of j at i * n + j: each j keeps agent (j + 1) % n's, and
    # the Adam moments of its weights with it.
    model = _model()
    model.learn(120)  # past learning_starts: the teammate optimizer has moments
    n = model.n_agents
    params = model.get_parameters()
    old_policy, old_adam = params["policy"], params["policy.teammate_optimizer"]
    names = [name for name, _ in model.policy.teammates.named_parameters()]
    for position, name in enumerate(names):
        tensor = old_policy[f"teammates.{name}"]
        if tensor.dim() > 1:  # agent-batched weights and biases
            old_policy[f"teammates.{name}"] = th.randn(n * n, *tensor.shape[1:])
            moments = old_adam["state"][old_adam["param_groups"][0]["params"][position]]
            for key in ("exp_avg", "exp_avg_sq"):
                moments[key] = th.rand(n * n, *tensor.shape[1:])
    keep = [((j + 1) % n) * n + j for j in range(n)]
    expected = {name: old_policy[f"teammates.{name}"] for name in names}
    expected_moments = [dict(old_adam["state"][idx]) for idx in old_adam["param_groups"][0]["params"]]

    fresh = _model()
    fresh.set_parameters(params)  # what CLWPO.load calls
    for position, (name, param) in enumerate(fresh.policy.teammates.named_parameters()):
        saved = expected[name]
        th.testing.assert_close(param.data, saved[keep] if saved.shape[0] == n * n else saved)
        state = fresh.policy.teammate_optimizer.state[param]
        old_moment = expected_moments[position]["exp_avg"]
        th.testing.assert_close(state["exp_avg"], old_moment[keep] if old_moment.shape[0] == n * n else old_moment)
    fresh.learn(120)  # Adam steps on the cut moments
    assert all(bool(th.isfinite(p).all()) for p in fresh.policy.teammates.parameters())
