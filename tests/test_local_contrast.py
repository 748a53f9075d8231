"""CLWPO's opt-in per-agent contrastive term (``local_contrastive_weight``): value, gradient routes, save/load, bad input."""

import numpy as np
import pytest
import torch as th

from sb3_clwpo import CLWPO
from sb3_clwpo.clwpo.cvb import info_nce
from sb3_clwpo.clwpo.latent_world_loss import cvb_loss
from tests.conftest import TINY_CLWPO, tiny_env

WEIGHT = 0.5


def tiny_model(**kwargs) -> CLWPO:
    return CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "mixed_precision": False, **kwargs})


@pytest.fixture(scope="module")
def trained() -> CLWPO:
    model = tiny_model(seed=0, local_contrastive_weight=WEIGHT)
    model.learn(100)
    return model


def test_default_model_has_no_per_agent_state_model_and_no_term() -> None:
    model = tiny_model(seed=0)
    assert model.policy.world.local_state is None
    model.learn(100)
    values = model.logger.name_to_value
    assert values["world_model/local_contrastive"] == 0.0 and values["world_model/local_contrastive_accuracy"] == 0.0


def test_term_is_the_mean_of_each_agents_info_nce_and_enters_the_total_with_its_weight(trained: CLWPO) -> None:
    policy = trained.policy
    local_state = policy.world.local_state
    assert local_state is not None
    th.manual_seed(3)
    data = trained.replay_buffer.sample(4, seq_len=5)
    posterior, prev_actions = trained.posterior(data)
    with_term = cvb_loss(policy.representation, policy.world, posterior, data, prev_actions, local_contrastive_weight=WEIGHT)
    without = cvb_loss(policy.representation, policy.world, posterior, data, prev_actions)
    # By hand: agent i's anchors are its projected local means, its candidates its projected embeddings.
    anchors = local_state.latent_projection(posterior.local_mean).flatten(0, 1)
    candidates = local_state.embed_projection(posterior.embed).flatten(0, 1)
    per_agent = [info_nce(anchors[:, i], candidates[:, i])[0] for i in range(trained.n_agents)]
    assert len({round(float(term.detach()), 6) for term in per_agent}) > 1  # the agents' terms differ: a mean, not a copy
    th.testing.assert_close(with_term.local_contrastive, th.stack(per_agent).mean())
    th.testing.assert_close(with_term.total, without.total + WEIGHT * with_term.local_contrastive)
    assert float(without.local_contrastive) == 0.0
    assert 0.0 <= float(with_term.local_contrastive_accuracy) <= 1.0


def test_gradient_reaches_only_the_own_agents_local_pathway(trained: CLWPO) -> None:
    # Agent 0's term must train agent 0's encoder, GRU, local head and projections, and nothing of the
    # other agents (their weights are separate slices) nor the global side (VAE, latent world).
    policy = trained.policy
    local_state = policy.world.local_state
    assert local_state is not None
    data = trained.replay_buffer.sample(4, seq_len=5)
    policy.zero_grad(set_to_none=True)
    posterior, _ = trained.posterior(data)
    anchors = local_state.latent_projection(posterior.local_mean).flatten(0, 1)
    candidates = local_state.embed_projection(posterior.embed).flatten(0, 1)
    info_nce(anchors[:, 0], candidates[:, 0])[0].backward()
    representation = policy.representation
    for module in (representation.local_head, representation.gru, local_state):
        per_agent = [p.grad for p in module.parameters() if p.dim() >= 2 and p.shape[0] == trained.n_agents]
        assert per_agent, "expected agent-batched weights"
        for grad in per_agent:
            assert grad is not None and float(grad[0].abs().sum()) > 0
            assert float(grad[1:].abs().sum()) == 0.0
    assert any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in representation.encoder.parameters())
    global_side = [*representation.vae_encoder.parameters(), *representation.vae_decoder.parameters()]
    global_side += [p for name, p in policy.world.named_parameters() if not name.startswith("local_state.")]
    assert all(p.grad is None or float(p.grad.abs().sum()) == 0.0 for p in global_side)


def test_training_logs_the_term_and_save_load_keeps_it(trained: CLWPO, tmp_path) -> None:
    values = trained.logger.name_to_value
    assert values["world_model/local_contrastive"] > 0.0
    env = tiny_env()
    obs = env.reset()
    actions = trained.predict(obs, deterministic=True)[0]
    trained.save(tmp_path / "model")
    loaded = CLWPO.load(tmp_path / "model", env=env)
    assert loaded.local_contrastive_weight == WEIGHT and loaded.policy.world.local_state is not None
    np.testing.assert_array_equal(actions, loaded.predict(obs, deterministic=True)[0])
    for key, value in trained.policy.state_dict().items():
        th.testing.assert_close(value, loaded.policy.state_dict()[key])
    loaded.learn(40, reset_num_timesteps=False)


def test_bad_weights_and_a_missing_state_model_are_reported() -> None:
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="local_contrastive_weight must be a finite float >= 0"):
            tiny_model(local_contrastive_weight=bad)
    with pytest.raises(ValueError, match="local_contrastive=False"):
        tiny_model(local_contrastive_weight=0.5, policy_kwargs={**TINY_CLWPO["policy_kwargs"], "local_contrastive": False})
    model = tiny_model(seed=0)
    model.learn(70)
    data = model.replay_buffer.sample(2, seq_len=3)
    posterior, prev_actions = model.posterior(data)
    with pytest.raises(ValueError, match="needs the per-agent state model"):
        cvb_loss(model.policy.representation, model.policy.world, posterior, data, prev_actions, local_contrastive_weight=1.0)
