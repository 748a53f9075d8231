"""CLWPO: module shapes, CVB composition, gradient routing, horizons, ablation flags, acting, bad input."""

import numpy as np
import pytest
import torch as th

from sb3_clwpo import CLWPO, make_vec_env
from sb3_clwpo.clwpo.cvb import info_nce, standard_normal_kl, variance_hinge
from sb3_clwpo.clwpo.imagination import ImaginationStart, imagination_actor_loss, imagination_value_loss, imagine
from sb3_clwpo.clwpo.latent_world_loss import cvb_loss
from sb3_clwpo.clwpo.teammate_models import teammate_loss
from sb3_clwpo.clwpo.world_model import symexp, symlog
from sb3_clwpo.common.evaluation import evaluate_team_policy
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from tests.conftest import TINY_CLWPO, VectorTeamEnv, tiny_env


def tiny_model(**kwargs) -> CLWPO:
    env = kwargs.pop("env", None) or tiny_env(continuous=kwargs.pop("continuous", False))
    return CLWPO("CnnPolicy", env, **{**TINY_CLWPO, **kwargs})


@pytest.fixture(scope="module")
def trained() -> CLWPO:
    model = tiny_model(seed=0)
    model.learn(300)
    return model


def test_shapes_through_every_module(trained: CLWPO) -> None:
    policy, n = trained.policy, trained.n_agents
    data = trained.replay_buffer.sample(3, seq_len=4)
    assert data.observations.shape == (3, 4, n, 1, 36, 36)
    prev_actions = policy.head.encode(data.actions)
    post = policy.representation.observe(data.observations, prev_actions, data.is_first)
    sizes = TINY_CLWPO["policy_kwargs"]
    assert post.embed.shape == (3, 4, n, sizes["embed_dim"])
    assert post.hidden.shape == (3, 4, n, sizes["hidden_dim"])
    assert post.local.shape == post.local_mean.shape == post.local_std.shape == (3, 4, n, sizes["local_dim"])
    assert post.global_latent.shape == (3, 4, sizes["global_dim"])
    assert bool((post.local_std > 0).all()) and bool((post.global_std > 0).all())
    assert policy.representation.decode_local(post.global_latent).shape == (3, 4, n, sizes["local_dim"])
    mean, std = policy.world.prior(post.global_latent[:, :-1], prev_actions[:, 1:])
    assert mean.shape == std.shape == (3, 3, sizes["global_dim"])
    assert policy.world.reward(post.global_latent).shape == (3, 4, n)
    feature_dim = sizes["hidden_dim"] + sizes["local_dim"] + sizes["embed_dim"]
    features = policy.representation.features(post.hidden, post.local_mean, post.embed)
    assert features.shape == (3, 4, n, feature_dim)
    th.testing.assert_close(features, th.cat([post.hidden, post.local_mean, post.embed], dim=-1))
    assert policy.representation.predict_embed(post.hidden, post.local_mean).shape == post.embed.shape
    assert policy.act(features[:, 0]).probs.shape == (3, n, 3)
    assert policy.teammate_params(features[:, 0].unsqueeze(-3).expand(-1, n, -1, -1)).shape == (3, n, n, 3)
    assert policy.critic(features[:, 0].flatten(-2), policy.head.encode(data.actions[:, 0]))[0].shape == (3, n, 3)
    start = ImaginationStart(post.policy_global[:, 0], post.hidden[:, 0], post.local_mean[:, 0], post.embed[:, 0])
    imagination = imagine(policy, start, th.tensor([1, 2, 3, 2, 1]), 0.99, 0.95)
    assert imagination.features.shape == (4, 3, n, n, feature_dim)
    assert imagination.returns.shape == imagination.mask.shape == imagination.entropy.shape == (3, 3, n)
    np.testing.assert_array_equal(imagination.mask.sum(0)[0].numpy(), [1, 2, 3, 2, 1])
    # Step 0 of every trajectory is the posterior's features; later steps take e^j from the embedding head.
    th.testing.assert_close(imagination.features[0, :, 2], features[:, 0])
    later = imagination.features[1]
    hidden_dim, local_end = sizes["hidden_dim"], sizes["hidden_dim"] + sizes["local_dim"]
    with policy.autocast():  # as imagine runs it
        predicted = policy.representation.predict_embed(later[..., :hidden_dim], later[..., hidden_dim:local_end])
    th.testing.assert_close(later[..., local_end:], predicted.float())


def test_cvb_terms_match_their_definitions(trained: CLWPO) -> None:
    policy = trained.policy
    th.manual_seed(1)
    data = trained.replay_buffer.sample(4, seq_len=5)
    prev_actions = policy.head.encode(data.actions)
    post = policy.representation.observe(data.observations, prev_actions, data.is_first)
    loss = cvb_loss(policy.representation, policy.world, post, data, prev_actions, kl_scale=0.5, vae_kl_scale=0.25)
    # Reward: 0.5 squared error of symlog rewards summed over agents, on rows that are not episode starts.
    error = 0.5 * ((policy.world.reward(post.global_latent) - symlog(data.rewards)) ** 2).sum(-1)
    mask = 1.0 - data.is_first
    th.testing.assert_close(loss.reward, (error * mask).sum() / mask.sum())
    th.testing.assert_close(loss.vae_kl, standard_normal_kl(post.global_mean, post.global_std).mean())
    decoded = policy.representation.decode_local(post.global_latent)
    th.testing.assert_close(loss.vae_rec, 0.5 * ((decoded - post.local) ** 2).sum(-1).mean())
    hinge = variance_hinge(post.policy_global.flatten(0, 1))
    th.testing.assert_close(loss.variance, hinge)
    predicted = policy.representation.predict_embed(post.hidden, post.local_mean)
    th.testing.assert_close(loss.embed, 0.5 * ((predicted - post.embed) ** 2).sum(-1).mean())
    expected = loss.contrastive + loss.reward + loss.continuation + 0.5 * loss.kl + 0.25 * loss.vae_kl + loss.vae_rec
    expected = expected + hinge + loss.embed
    th.testing.assert_close(loss.total, expected)
    unhinged = cvb_loss(
        policy.representation, policy.world, post, data, prev_actions, kl_scale=0.5, vae_kl_scale=0.25, variance_weight=0.0
    )
    th.testing.assert_close(unhinged.total, expected - hinge)
    assert float(loss.kl.detach()) >= 1.0 - 1e-6  # free nats floor


def test_contrastive_term_reads_the_noise_free_state(trained: CLWPO) -> None:
    # InfoNCE scores the VAE encoder's mean on the local means (policy_global) against the centred
    # observation embeddings: it is the same for two posterior passes with different sampling noise,
    # and matches info_nce on those inputs.
    policy = trained.policy
    data = trained.replay_buffer.sample(4, seq_len=5)
    prev_actions = policy.head.encode(data.actions)
    terms = []
    for seed in (1, 2):
        th.manual_seed(seed)
        post = policy.representation.observe(data.observations, prev_actions, data.is_first)
        terms.append(cvb_loss(policy.representation, policy.world, post, data, prev_actions))
    assert not th.allclose(terms[0].vae_rec, terms[1].vae_rec)  # the samples did differ
    th.testing.assert_close(terms[0].contrastive, terms[1].contrastive)
    anchors = policy.world.state_projection(post.policy_global).flatten(0, 1)
    candidates = policy.world.obs_projection(post.embed.flatten(-2)).flatten(0, 1)
    th.testing.assert_close(terms[1].contrastive, info_nce(anchors, candidates)[0])


def test_world_model_loss_is_the_cvb_with_the_models_weights(trained: CLWPO, monkeypatch: pytest.MonkeyPatch) -> None:
    # The world-model step of _update goes through world_model_loss: one autocast representation pass and
    # cvb_loss with the model's weights (not cvb_loss's defaults).
    settings = {"kl_scale": 0.37, "free_nats": 0.2, "vae_kl_scale": 0.9, "kl_balance": 0.6, "variance_weight": 0.3}
    for name, value in {**settings, "contrastive_temperature": 0.5}.items():
        monkeypatch.setattr(trained, name, value)
    policy = trained.policy
    data = trained.replay_buffer.sample(4, seq_len=5)
    prev_actions = policy.head.encode(data.actions)
    th.manual_seed(3)
    with policy.autocast():
        post = policy.representation.observe(data.observations, prev_actions, data.is_first)
    expected = cvb_loss(policy.representation, policy.world, post, data, prev_actions, temperature=0.5, **settings)
    th.manual_seed(3)
    posterior, loss = trained.world_model_loss(data)
    th.testing.assert_close(posterior.policy_global, post.policy_global)
    for name, value in loss._asdict().items():
        th.testing.assert_close(value, getattr(expected, name), msg=name)
    th.manual_seed(3)
    alone, encoded = trained.posterior(data)
    th.testing.assert_close(encoded, prev_actions)
    for name, value in alone._asdict().items():
        th.testing.assert_close(value, getattr(post, name), msg=name)


def test_symlog_reward_scale() -> None:
    x = th.tensor([-45.0, -1.0, 0.0, 0.5, 22.6])
    th.testing.assert_close(symlog(x), th.sign(x) * th.log(1 + x.abs()))
    th.testing.assert_close(symexp(symlog(x)), x)
    assert float(symlog(th.tensor(45.0))) < 4.0  # heavy tails compressed


def test_policy_side_reads_posterior_means(trained: CLWPO) -> None:
    policy = trained.policy
    data = trained.replay_buffer.sample(2, seq_len=3)
    post = policy.representation.observe(data.observations, policy.head.encode(data.actions), data.is_first)
    th.testing.assert_close(post.policy_global, policy.representation.infer_global(post.local_mean)[0])
    # Acting is deterministic in the latent: the same inputs give the same next state even when sampling actions.
    obs = tiny_env(n_envs=1).reset()
    _, state_a = trained.predict(obs, deterministic=False)
    _, state_b = trained.predict(obs, deterministic=False)
    np.testing.assert_allclose(state_a[1], state_b[1])


def _grads(module: th.nn.Module) -> bool:
    return any(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in module.parameters())


def _zero(policy) -> None:
    for p in policy.parameters():
        p.grad = None


def test_gradients_flow_where_the_paper_says(trained: CLWPO) -> None:
    policy = trained.policy
    data = trained.replay_buffer.sample(4, seq_len=5)
    prev_actions = policy.head.encode(data.actions)
    others = {"actor": policy.actor, "critic": policy.critic, "value": policy.value, "teammates": policy.teammates}

    _zero(policy)
    post = policy.representation.observe(data.observations, prev_actions, data.is_first)
    cvb_loss(policy.representation, policy.world, post, data, prev_actions).total.backward()
    assert _grads(policy.representation.encoder) and _grads(policy.world.transition) and _grads(policy.world.reward)
    assert not any(_grads(module) for module in others.values())

    _zero(policy)
    features = policy.representation.features(post.hidden, post.local_mean, post.embed).detach()[:, :-1].flatten(0, 1)
    teammate_loss(policy, features, data.actions[:, 1:].flatten(0, 1), th.ones(features.shape[:2]))[0].backward()
    assert _grads(policy.teammates)
    assert not any(_grads(m) for m in (policy.actor, policy.critic, policy.value, policy.representation, policy.world))

    # Imagination: the actor loss reaches the actor only, with either gradient; the value loss the value only.
    start = ImaginationStart(*(x.flatten(0, 1) for x in (post.policy_global, post.hidden, post.local_mean, post.embed)))
    frozen = (policy.representation, policy.world, policy.teammates, policy.critic, policy.value, policy.value_target)
    _zero(policy)
    imagination = imagine(policy, start, th.full((5,), 3), 0.99, 0.95)
    imagination_actor_loss(imagination, th.full((5,), 0.1), 2.0).backward()
    assert _grads(policy.actor)
    assert not any(_grads(module) for module in frozen)
    # With a reward head that says nothing, the returns are the bootstrapped values alone: the actor still
    # learns, through the frozen value target, from where its actions lead.
    _zero(policy)
    world_reward = policy.world.predict_reward
    policy.world.predict_reward = lambda state: th.zeros(*state.shape[:-1], 5)  # type: ignore[method-assign]
    try:
        silent = imagine(policy, start, th.full((5,), 1), 0.99, 0.95)
    finally:
        policy.world.predict_reward = world_reward  # type: ignore[method-assign]
    imagination_actor_loss(silent, th.zeros(5)).backward()
    assert _grads(policy.actor)
    assert not any(_grads(module) for module in frozen)
    _zero(policy)
    imagination_value_loss(policy, imagination).backward()
    assert _grads(policy.value)
    assert not any(_grads(m) for m in (policy.actor, policy.representation, policy.world, policy.teammates, policy.critic))
    _zero(policy)


def _update_gradients(
    model: CLWPO, data: MultiAgentSequenceSamples, monkeypatch: pytest.MonkeyPatch, weight: float
) -> dict[str, list[th.Tensor]]:
    """The gradients each optimizer would step on in one ``_update`` (every step is a no-op, so nothing moves)."""
    policy, seen = model.policy, {}
    optimizers = {
        "world_model": policy.world_model_optimizer, "critic": policy.critic_optimizer, "actor": policy.actor_optimizer,
        "teammates": policy.teammate_optimizer, "value": policy.value_optimizer, "ent_coef": model.ent_coef_optimizer,
    }  # fmt: skip

    def recorder(name: str, optimizer: th.optim.Optimizer):
        def step(*args, **kwargs) -> None:
            params = [p for group in optimizer.param_groups for p in group["params"]]
            seen[name] = [th.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]

        return step

    for name, optimizer in optimizers.items():
        monkeypatch.setattr(optimizer, "step", recorder(name, optimizer))
    monkeypatch.setattr(model, "critic_representation_weight", weight)
    th.manual_seed(5)
    model._update(data)
    return seen


def test_critic_representation_weight_routes_the_td_error_into_the_representation(monkeypatch: pytest.MonkeyPatch) -> None:
    # Weight w: the representation steps on grad(CVB) + w * grad(critic loss through s_t); the critics'
    # gradient and every other module's are the same for every w (the value of s_t does not change).
    # In fp32, so that the only differences between the three updates are the gradients' routes.
    model = tiny_model(seed=1, mixed_precision=False)
    model.learn(100)
    data = model.replay_buffer.sample(4, seq_len=5)
    grads = {w: _update_gradients(model, data, monkeypatch, w) for w in (0.0, 0.5, 1.0)}
    n_representation = len(list(model.policy.representation.parameters()))

    # The critics' input is `state + w * (attached - state)`: equal to `state` up to fp32 rounding, which the
    # critics and everything downstream of them amplify a little; tolerances fit that, not one CPU's rounding.
    def close(actual: th.Tensor, expected: th.Tensor) -> None:
        th.testing.assert_close(actual, expected, rtol=1e-3, atol=1e-4 * max(1.0, float(expected.abs().max())))

    for name in ("critic", "teammates", "actor", "value"):
        for g0, g1 in zip(grads[0.0][name], grads[1.0][name], strict=True):
            close(g1, g0)
    world_model = list(zip(*(grads[w]["world_model"] for w in (0.0, 0.5, 1.0)), strict=True))
    representation, world = world_model[:n_representation], world_model[n_representation:]
    for g0, g_half, g1 in world:  # the critics read the representation's features, never the latent world
        close(g1, g0)
        close(g_half, g0)
    # The TD error does reach the representation, and linearly in w.
    assert any(float((g1 - g0).abs().max()) > 1e-2 * max(1.0, float(g0.abs().max())) for g0, _, g1 in representation)
    for g0, g_half, g1 in representation:
        close(g_half - g0, 0.5 * (g1 - g0))


def test_each_agent_has_its_own_critics(tmp_path) -> None:
    """Eq. 3-4's w_i: a critic network per agent; ``share_agent_params`` shares one (an id tells agents apart)."""
    model = tiny_model(seed=3)
    critic = model.policy.critic
    assert all(net[0].weight.shape[0] == 5 and not net[0].shared for net in critic.q_networks)
    shared = tiny_model(policy_kwargs={**TINY_CLWPO["policy_kwargs"], "share_agent_params": True})
    assert all(net[0].weight.shape[0] == 1 for net in shared.policy.critic.q_networks)
    # Agent 2's Q reaches agent 2's weights only.
    state = th.randn(3, 5 * model.policy.representation.feature_dim)
    actions = th.nn.functional.one_hot(th.randint(0, 3, (3, 5)), 3).float()
    critic(state, actions)[0][:, 2].sum().backward()
    grad = critic.q_networks[0][0].weight.grad
    assert grad is not None and bool(grad[2].abs().sum() > 0)
    assert float(grad[[0, 1, 3, 4]].abs().sum()) == 0.0
    model.learn(100)
    model.save(tmp_path / "clwpo")
    loaded = CLWPO.load(tmp_path / "clwpo", env=tiny_env())
    for key, value in model.policy.critic.state_dict().items():
        th.testing.assert_close(value, loaded.policy.critic.state_dict()[key])


def test_update_logs_the_critics_action_gap() -> None:
    model = tiny_model(seed=2)
    model.learn(100)
    logs = model._update(model.replay_buffer.sample(4, seq_len=5))
    # max_a Q - min_a Q of every agent's own actions: never negative, and the tiny critics do tell actions apart.
    assert np.isfinite(logs["train/q_action_gap"]) and logs["train/q_action_gap"] > 0


def test_one_representation_pass_per_update(trained: CLWPO) -> None:
    calls = []
    handle = trained.policy.representation.encoder.register_forward_hook(lambda *args: calls.append(1))
    try:
        trained.train(gradient_steps=2, batch_size=4)
    finally:
        handle.remove()
    assert len(calls) == 2


def test_rollout_lengths_fixed_and_adaptive() -> None:
    fixed = tiny_model(rollout_length="fixed", rollout_k=3)
    fixed.learn(200)
    np.testing.assert_array_equal(fixed.rollout_horizons().numpy(), [3] * 5)
    adaptive = tiny_model(rollout_k=4)
    adaptive.teammate_error_tracker.update(th.tensor([[0.0, 0.1, 0.1, 0.1, 0.4]] * 5) * (1 - th.eye(5)) + th.eye(5) * 0.3)
    horizons = adaptive.rollout_horizons()
    assert horizons[0].item() == 1  # ceil(4 * 0.1 / 0.4)
    assert bool((horizons >= 1).all()) and bool((horizons <= 4).all())
    adaptive.learn(200)
    assert "rollout_length/piston_0" in adaptive.logger.name_to_value


def test_ablation_flags_change_what_they_should() -> None:
    rec = tiny_model(contrastive=False)
    assert hasattr(rec.policy.world, "decoder") and not hasattr(rec.policy.world, "state_projection")
    rec.learn(200)
    assert rec.logger.name_to_value["world_model/contrastive_accuracy"] == 0.0
    image_only = tiny_model(model_free_weight=0.0)
    image_only.learn(200)
    values = image_only.logger.name_to_value
    assert values["train/actor_loss"] == pytest.approx(values["train/imagination_loss"], rel=1e-5, abs=1e-6)
    hpo = tiny_model(model_free_weight=1.0)
    hpo.learn(200)
    values = hpo.logger.name_to_value
    assert values["train/actor_loss"] == pytest.approx(
        values["train/masac_actor_loss"] + values["train/imagination_loss"], rel=1e-4, abs=1e-5
    )
    # CLWPO-masac: MASAC on the features alone; imagination and the values it trains are skipped.
    masac_only = tiny_model(imagination=False)
    value_before = [p.detach().clone() for p in masac_only.policy.value.parameters()]
    actor_before = [p.detach().clone() for p in masac_only.policy.actor.parameters()]
    masac_only.learn(200)
    values = masac_only.logger.name_to_value
    assert "train/imagination_loss" not in values and "train/value_loss" not in values
    assert values["train/actor_loss"] == pytest.approx(values["train/masac_actor_loss"], rel=1e-5, abs=1e-6)
    for before, after in zip(value_before, masac_only.policy.value.parameters(), strict=True):
        th.testing.assert_close(before, after.detach(), rtol=0, atol=0)
    assert any(not th.equal(b, a) for b, a in zip(actor_before, masac_only.policy.actor.parameters(), strict=True))


@pytest.mark.parametrize("continuous", [False, True])
def test_learn_and_log_every_cvb_term(continuous: bool) -> None:
    model = tiny_model(continuous=continuous)
    model.learn(250)
    for key in ("contrastive", "reward", "kl", "vae_kl", "vae_rec", "continuation"):
        assert np.isfinite(model.logger.name_to_value[f"world_model/{key}"])
    for key in ("teammates/error_of_piston_1", "teammates/loss", "train/value_loss", "train/critic_loss"):
        assert key in model.logger.name_to_value


def test_acting_is_decentralised(trained: CLWPO) -> None:
    env = tiny_env(n_envs=1)
    obs = env.reset()
    actions, state = trained.predict(obs, deterministic=True)
    changed = obs.copy()
    changed[3] = 255 - changed[3]  # agent 3's observation only
    actions2, state2 = trained.predict(changed, deterministic=True)
    keep = [0, 1, 2, 4]
    np.testing.assert_array_equal(actions[keep], actions2[keep])
    for a, b in zip(state, state2, strict=True):
        np.testing.assert_allclose(a[keep], b[keep])
    assert not np.allclose(state[1][3], state2[1][3])  # its local latent s^3 (h^3 depends on the past only)
    # Each actor reads its own features [h^i, s^i, e^i]: a change to agent 3's features changes agent 3's actor only.
    policy = trained.policy
    features = th.randn(1, 5, policy.representation.feature_dim, generator=th.Generator().manual_seed(0))
    moved = features.clone()
    moved[0, 3, :2] += 5.0
    th.testing.assert_close(policy.actor(moved)[0, keep], policy.actor(features)[0, keep])
    assert not th.allclose(policy.actor(moved)[0, 3], policy.actor(features)[0, 3])
    # The GRU state is carried across steps and reset on episode start.
    _, carried = trained.predict(obs, state=state, episode_start=np.zeros(5), deterministic=True)
    _, restarted = trained.predict(obs, state=state, episode_start=np.ones(5), deterministic=True)
    np.testing.assert_allclose(restarted[0], state[0], rtol=1e-5, atol=1e-6)
    assert not np.allclose(carried[0], state[0])


def test_same_seed_same_parameters() -> None:
    params = []
    for _ in range(2):
        model = tiny_model(env=tiny_env(seed=2), seed=2)
        model.learn(200)
        params.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert th.equal(params[0], params[1])


def test_bad_arguments() -> None:
    env = tiny_env()
    with pytest.raises(ValueError, match="rollout_k"):
        CLWPO("CnnPolicy", env, rollout_k=0)
    with pytest.raises(ValueError, match="imagination_batch_size"):
        CLWPO("CnnPolicy", env, imagination_batch_size=0)
    with pytest.raises(ValueError, match="rollout_length"):
        CLWPO("CnnPolicy", env, rollout_length="long")
    with pytest.raises(ValueError, match="model_free_weight"):
        CLWPO("CnnPolicy", env, model_free_weight=-1.0)
    with pytest.raises(ValueError, match="model_free_weight"):
        CLWPO("CnnPolicy", env, model_free_weight=float("nan"))
    with pytest.raises(ValueError, match="imagination must be True"):
        CLWPO("CnnPolicy", env, imagination=0)
    with pytest.raises(ValueError, match="leaves nothing to train the actors"):
        CLWPO("CnnPolicy", env, model_free_weight=0.0, imagination=False)
    for weight in (-0.5, float("inf")):
        with pytest.raises(ValueError, match="critic_representation_weight"):
            CLWPO("CnnPolicy", env, critic_representation_weight=weight)
    with pytest.raises(ValueError, match="variance_weight"):
        CLWPO("CnnPolicy", env, variance_weight=-1.0)
    with pytest.raises(ValueError, match="kl_balance"):
        CLWPO("CnnPolicy", env, kl_balance=1.5)
    with pytest.raises(ValueError, match="contrastive_temperature"):
        CLWPO("CnnPolicy", env, contrastive_temperature=0.0)
    # The algorithm's own arguments are not silently overridden by the same setting in policy_kwargs.
    with pytest.raises(ValueError, match=r"contrastive=\.\.\. to CLWPO itself"):
        CLWPO("CnnPolicy", env, contrastive=True, policy_kwargs={"contrastive": False})
    with pytest.raises(ValueError, match="world_model_learning_rate"):
        CLWPO("CnnPolicy", env, policy_kwargs={"world_model_lr": 1e-3})
    with pytest.raises(ValueError, match="longer than an episode"):
        CLWPO("CnnPolicy", env, seq_len=17)  # max_cycles=15: 16 rows at most
    with pytest.raises(ValueError, match='Use "CnnPolicy"'):
        CLWPO("MlpPolicy", env)


def test_save_load_keeps_teammate_errors_and_horizons(trained: CLWPO, tmp_path) -> None:
    trained.save(tmp_path / "clwpo")
    loaded = CLWPO.load(tmp_path / "clwpo", env=tiny_env())
    th.testing.assert_close(loaded.teammate_error_tracker.errors, trained.teammate_error_tracker.errors)
    assert th.equal(loaded.rollout_horizons(), trained.rollout_horizons())
    for name in ("world_model_optimizer", "teammate_optimizer", "value_optimizer"):
        saved = getattr(trained.policy, name).state_dict()["state"]
        assert len(saved) > 0
        th.testing.assert_close(saved[0]["exp_avg"], getattr(loaded.policy, name).state_dict()["state"][0]["exp_avg"])
    for key, value in trained.policy.value_target.state_dict().items():
        th.testing.assert_close(value, loaded.policy.value_target.state_dict()[key])


def test_mixed_precision_switch() -> None:
    off = tiny_model(mixed_precision=False)
    assert off.use_mixed_precision is False and off.policy.mixed_precision is False
    off.learn(150)
    auto = tiny_model(mixed_precision="auto")
    assert auto.policy.mixed_precision == auto.use_mixed_precision
    with pytest.raises(ValueError, match="mixed_precision"):
        tiny_model(mixed_precision="fast")


def test_learns_a_cooperative_team_task() -> None:
    # As SB3's test_identity.py: two agents see the same random 4-d vector and are rewarded (1 each) only when
    # both pick the action that matches the sign of its first entry. A random team scores 10 * 1/4 = 2.5 per
    # 10-step episode, a perfect one 10; CLWPO must get most of the way in 2000 agent-steps.
    env = make_vec_env(VectorTeamEnv, n_envs=2, seed=0)
    model = CLWPO(
        "MlpPolicy", env, seed=0, learning_starts=200, batch_size=16, seq_len=4, buffer_size=3000, train_freq=1,
        learning_rate=1e-3, world_model_learning_rate=1e-3,
        policy_kwargs={"embed_dim": 16, "hidden_dim": 16, "local_dim": 8, "global_dim": 8, "mlp_dim": 32, "net_arch": [32]},
    )  # fmt: skip
    model.learn(2000)
    returns, _ = evaluate_team_policy(model, make_vec_env(VectorTeamEnv, n_envs=1, seed=100), 20, deterministic=True)
    assert float(np.mean(returns)) >= 7.5


def test_recurrent_state_from_another_number_of_envs_is_named(trained: CLWPO) -> None:
    _, state = trained.predict(tiny_env(n_envs=2).reset())
    obs = tiny_env(n_envs=1).reset()
    with pytest.raises(ValueError, match=r"state must be the \(h, s, a\) tuple .* for these 5 envs.*state=None"):
        trained.predict(obs, state=state)


@pytest.mark.parametrize("learning_rate", ["0.001", None, True])
def test_learning_rate_must_be_a_number_or_schedule(learning_rate: object) -> None:
    with pytest.raises(ValueError, match=r"learning_rate must be a float or a schedule.*learning_rate=3e-4"):
        CLWPO("CnnPolicy", tiny_env(), learning_rate=learning_rate)  # type: ignore[arg-type]


def test_temperatures_take_their_own_learning_rate() -> None:
    # The temperatures (Eq. 5) step at ent_coef_learning_rate, which the learning-rate schedule does not override;
    # without it they follow learning_rate, as in SB3's SAC.
    model = tiny_model(seed=0, learning_rate=1e-4, ent_coef_learning_rate=5e-3)
    model.learn(150)
    assert model.ent_coef_optimizer is not None
    assert model.ent_coef_optimizer.param_groups[0]["lr"] == 5e-3
    assert model.policy.actor_optimizer.param_groups[0]["lr"] == 1e-4
    same = tiny_model(seed=0, learning_rate=1e-4, ent_coef_learning_rate=None)
    same.learn(150)
    assert same.ent_coef_optimizer is not None and same.ent_coef_optimizer.param_groups[0]["lr"] == 1e-4
    # Faster temperatures move further in the same number of updates.
    moved = float(model.log_ent_coef.abs().max())  # from log 1 = 0, the default start
    assert moved > 5 * float(same.log_ent_coef.abs().max())
    with pytest.raises(ValueError, match="ent_coef_learning_rate"):
        tiny_model(ent_coef_learning_rate=-1.0)
    # The default target entropy of discrete actions is half of a uniform policy's (MASAC's: 0.89 of it).
    assert model.target_entropy_value == pytest.approx(0.5 * np.log(model.action_space.n))
