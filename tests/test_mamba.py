"""MAMBA: discrete latents and KL balancing, PPO in imagination, attention across agents, gradient routing, acting."""

import math
from typing import Any

import numpy as np
import pytest
import torch as th

from sb3_clwpo import MAMBA, make_vec_env
from sb3_clwpo.common.evaluation import evaluate_team_policy
from sb3_clwpo.experiments.runs.config import read_hyperparams, split_hyperparams
from sb3_clwpo.experiments.runs.registry import get_spec
from sb3_clwpo.experiments.runs.train import check_algo_kwargs
from sb3_clwpo.mamba.imagination import ImaginedTrajectories, imagine, ppo_actor_loss, value_loss
from sb3_clwpo.mamba.latent import balanced_categorical_kl, categorical_kl, straight_through_sample
from sb3_clwpo.mamba.world_model import RSSMState
from sb3_clwpo.mamba.world_model_loss import world_model_loss
from tests.conftest import TINY_MAMBA, TINY_MAMBA_POLICY, VectorTeamEnv, tiny_env


def tiny_model(**kwargs: Any) -> MAMBA:
    env = kwargs.pop("env", None) or tiny_env()
    return MAMBA("CnnPolicy", env, **{**TINY_MAMBA, **kwargs})


@pytest.fixture(scope="module")
def trained() -> MAMBA:
    model = tiny_model(seed=0)
    model.learn(200)
    return model


# --- discrete latents and the KL -------------------------------------------------------------------------------


def test_kl_balancing_by_hand() -> None:
    # Two categoricals of two classes: q = (0.5, 0.5) and p = (0.2, 0.8) in the first, q = p in the second.
    logits_q = th.tensor([[0.0, 0.0, 0.3, -0.1]], requires_grad=True)
    logits_p = th.tensor([[math.log(0.2), math.log(0.8), 0.3, -0.1]], requires_grad=True)
    first = 0.5 * math.log(0.5 / 0.2) + 0.5 * math.log(0.5 / 0.8)  # 0.2231
    kl = categorical_kl(logits_q, logits_p, 2)
    th.testing.assert_close(kl, th.tensor([first / 2]))  # summed over classes, averaged over the categoricals
    balanced = balanced_categorical_kl(logits_q, logits_p, 2, balance=0.8)
    th.testing.assert_close(balanced, kl)  # both sides have the value of KL(q || p)
    balanced.sum().backward()
    assert logits_p.grad is not None and logits_q.grad is not None
    # d KL / d logits_p = p - q on the prior side, with weight 0.8 and the 1/2 of the mean over categoricals.
    th.testing.assert_close(logits_p.grad[0, :2], 0.8 / 2 * th.tensor([0.2 - 0.5, 0.8 - 0.5]))
    # d KL / d logits_q_j = q_j (log q_j / p_j - KL) on the posterior side, with weight 0.2.
    grad_q = [0.5 * (math.log(0.5 / 0.2) - first), 0.5 * (math.log(0.5 / 0.8) - first)]
    th.testing.assert_close(logits_q.grad[0, :2], 0.2 / 2 * th.tensor(grad_q))
    th.testing.assert_close(logits_q.grad[0, 2:], th.zeros(2), atol=1e-7, rtol=0)  # q = p there
    # Free nats: both sides below the floor take its value and pass no gradient.
    logits_q.grad = logits_p.grad = None
    floored = balanced_categorical_kl(logits_q, logits_p, 2, balance=0.8, free_nats=0.5)
    th.testing.assert_close(floored, th.tensor([0.5]))
    floored.sum().backward()
    assert float(logits_q.grad.abs().sum() + logits_p.grad.abs().sum()) == 0.0  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="balance"):
        balanced_categorical_kl(logits_q, logits_p, 2, balance=1.5)


def test_straight_through_latent_is_one_hot_forward_and_probabilities_backward() -> None:
    th.manual_seed(0)
    logits = th.randn(5, 3 * 4, requires_grad=True)
    latent = straight_through_sample(logits, n_categoricals=3)
    grouped = latent.sample.detach().view(5, 3, 4)
    # One-hot up to the rounding of one_hot + probs - probs.
    th.testing.assert_close(grouped, th.nn.functional.one_hot(grouped.argmax(-1), 4).float())
    th.testing.assert_close(latent.probs, th.softmax(logits.detach().view(5, 3, 4), -1))
    weights = th.randn(5, 12)
    (latent.sample * weights).sum().backward()
    expected = th.autograd.grad((th.softmax(logits.view(5, 3, 4), -1).flatten(-2) * weights).sum(), logits)[0]
    assert logits.grad is not None
    th.testing.assert_close(logits.grad, expected)
    mode = straight_through_sample(logits, 3, deterministic=True).sample.detach().view(5, 3, 4)
    th.testing.assert_close(mode.argmax(-1), logits.detach().view(5, 3, 4).argmax(-1))


# --- PPO in imagination ----------------------------------------------------------------------------------------


def test_ppo_loss_by_hand() -> None:
    # -min(rho A, clip(rho, 1 - eps, 1 + eps) A). Two actions at 1/2 each, taken with old probability 1/4: rho = 2,
    # clipped to 1.2 for A = 1 (loss -1.2), not for A = -1 (loss 2).
    logits = th.zeros(2, 2, requires_grad=True)
    old = th.full((2,), math.log(0.25))
    ppo = ppo_actor_loss(logits, th.tensor([0, 1]), old, th.tensor([1.0, -1.0]), clip_range=0.2, ent_coef=0.1)
    th.testing.assert_close(ppo.surrogate, th.tensor((-1.2 + 2.0) / 2))
    th.testing.assert_close(ppo.entropy, th.tensor(math.log(2.0)))
    th.testing.assert_close(ppo.loss, th.tensor(0.4 - 0.1 * math.log(2.0)))
    th.testing.assert_close(ppo.clip_fraction, th.tensor(1.0))
    th.testing.assert_close(ppo.approx_kl, th.tensor(1.0 - math.log(2.0)))
    ppo.loss.backward()
    assert logits.grad is not None
    # The clipped sample passes no surrogate gradient: only the entropy (zero at uniform) and the A = -1 sample do.
    th.testing.assert_close(logits.grad[0], th.zeros(2))
    assert float(logits.grad[1, 1]) > 0  # lowering the probability of the action with A = -1
    # A mask drops samples from every term; rho = 1/2 with A = 1 is clipped from below: loss -min(0.5, 0.8) = -0.5.
    old = th.tensor([math.log(0.25), math.log(1.0)])
    masked = ppo_actor_loss(logits, th.tensor([0, 1]), old, th.tensor([1.0, 1.0]), 0.2, 0.0, th.tensor([0.0, 1.0]))
    th.testing.assert_close(masked.surrogate, th.tensor(-0.5))
    th.testing.assert_close(masked.clip_fraction, th.tensor(1.0))
    th.testing.assert_close(value_loss(th.tensor([1.0, 3.0]), th.tensor([0.0, 1.0])), th.tensor(1.25))
    th.testing.assert_close(value_loss(th.tensor([1.0, 3.0]), th.tensor([0.0, 1.0]), th.tensor([1.0, 0.0])), th.tensor(0.5))


def test_advantage_normalizations() -> None:
    model = tiny_model()
    returns = th.tensor([[[1.0, 3.0]], [[5.0, 7.0]]])
    ones = th.ones_like(returns)
    imagined = ImaginedTrajectories(returns, returns.long(), returns, returns, ones, returns, ones)
    raw = returns - 1.0
    th.testing.assert_close(model.advantages(imagined), (raw - raw.mean()) / (raw.std() + 1e-4))
    model.advantage_normalization = "none"
    th.testing.assert_close(model.advantages(imagined), raw)


# --- modules, attention and gradients --------------------------------------------------------------------------


def test_shapes_through_every_module(trained: MAMBA) -> None:
    policy, n, sizes = trained.policy, trained.n_agents, TINY_MAMBA_POLICY
    hidden, latent = sizes["hidden_dim"], sizes["n_categoricals"] * sizes["n_classes"]
    world_model = policy.world_model
    data = trained.replay_buffer.sample(3, seq_len=4)
    post = world_model.observe(data.observations, policy.head.encode(data.actions), data.is_first)
    assert post.embed.shape == (3, 4, n, sizes["embed_dim"])
    assert post.hidden.shape == (3, 4, n, hidden)
    assert post.latent.shape == post.prior_logits.shape == post.post_logits.shape == (3, 4, n, latent)
    features = world_model.features(post.hidden, post.latent)
    assert features.shape == (3, 4, n, hidden + latent) and world_model.feature_dim == hidden + latent
    assert world_model.decoder(features).shape == data.observations.shape
    assert world_model.predict_reward(features).shape == world_model.continuation_logits(features).shape == (3, 4, n)
    assert world_model.messages(post.latent, policy.head.encode(data.actions)).shape == (3, 4, n, sizes["attention_dim"])
    assert policy.actor_logits(features).shape == (3, 4, n, 3) and policy.values(features).shape == (3, 4, n)
    start = RSSMState(post.hidden.flatten(0, 1), post.latent.flatten(0, 1))
    imagined = imagine(policy, start, horizon=5, gamma=0.99, lam=0.95)
    assert imagined.features.shape == (5, 12, n, hidden + latent)
    for name in ("actions", "old_log_probs", "returns", "values", "rewards", "mask"):
        assert getattr(imagined, name).shape == (5, 12, n), name
    th.testing.assert_close(imagined.features[0], features.flatten(0, 1))  # imagination starts at the posterior
    # Every agent's imagined reward is the team's (the mean over agents), as in the reference.
    th.testing.assert_close(imagined.rewards, imagined.rewards.mean(-1, keepdim=True).expand(-1, -1, n))


def test_world_model_loss_terms(trained: MAMBA) -> None:
    policy = trained.policy
    data = trained.replay_buffer.sample(4, seq_len=5)
    th.manual_seed(0)
    posterior, loss = trained.world_model_loss(data)
    kl = balanced_categorical_kl(posterior.post_logits, posterior.prior_logits, 4).mean()
    th.testing.assert_close(loss.kl, kl)
    th.testing.assert_close(loss.total, loss.reconstruction + loss.reward + loss.continuation + kl)
    scaled = world_model_loss(policy.world_model, posterior, data, kl_scale=0.5)
    th.testing.assert_close(scaled.total, loss.total - 0.5 * kl)
    weighted = world_model_loss(policy.world_model, posterior, data, reward_scale=10.0)
    th.testing.assert_close(weighted.total, loss.total + 9.0 * loss.reward)


def test_reward_loss_is_half_squared_error_so_it_fits_the_mean(trained: MAMBA, monkeypatch: pytest.MonkeyPatch) -> None:
    # Pistonball's per-step rewards: mostly the -0.1 time penalty, with bursts far outside [-1, 1]. A Huber head fits
    # their median (-0.1: nothing to imagine); the half squared error fits their mean.
    world_model = trained.policy.world_model
    data = trained.replay_buffer.sample(2, seq_len=3)
    rewards = th.full_like(data.rewards, -0.1)
    rewards[:, 2, 0] = 8.0
    data = data._replace(rewards=rewards, is_first=th.zeros_like(data.is_first), active=th.ones_like(data.active))
    posterior, _ = trained.world_model_loss(data)
    rows = 2 * 2 * trained.n_agents  # (B, T - 1, n) transitions, two of them with reward 8
    for prediction, expected in ((0.0, (2 * 8.0**2 + (rows - 2) * 0.1**2) / 2 / rows), (-0.1, 2 * 8.1**2 / 2 / rows)):
        monkeypatch.setattr(world_model, "predict_reward", lambda features, c=prediction: th.full(features.shape[:-1], c))
        assert world_model_loss(world_model, posterior, data).reward.item() == pytest.approx(expected, rel=1e-5)


def test_attention_mixes_agents(trained: MAMBA) -> None:
    world_model, n = trained.policy.world_model, trained.n_agents
    world_model.eval()
    generator = th.Generator().manual_seed(0)
    latent = straight_through_sample(th.randn(2, n, world_model.latent_dim, generator=generator), 4).sample
    state = RSSMState(th.randn(2, n, world_model.hidden_dim, generator=generator), latent)
    action = trained.policy.head.encode(th.randint(0, 3, (2, n), generator=generator))
    changed = action.clone()
    changed[:, 3] = trained.policy.head.encode(th.tensor(2)) if int(action[0, 3].argmax()) != 2 else changed[:, 3].roll(1, -1)
    with th.no_grad():
        base, moved = world_model.recur(state, action), world_model.recur(state, changed)
    # Agent 3's action changes every agent's deterministic state h^i: the messages reach all of them.
    for agent in range(n):
        assert not th.allclose(base[:, agent], moved[:, agent]), agent
    # The critic reads every agent's features; the actors only their own.
    features = world_model.features(state.hidden, state.latent)
    shifted = features.clone()
    shifted[:, 3] += 1.0
    with th.no_grad():
        assert not th.allclose(trained.policy.values(features)[:, 0], trained.policy.values(shifted)[:, 0])
        logits, logits_shifted = trained.policy.actor_logits(features), trained.policy.actor_logits(shifted)
    th.testing.assert_close(logits[:, :3], logits_shifted[:, :3])


def test_execution_communicates(trained: MAMBA) -> None:
    # At predict, agent 3's observation changes its own latent at once and its teammates' states one step later,
    # through the attention of the transition (MAMBA's messages), never within the same step.
    obs = tiny_env(n_envs=1).reset()
    changed = obs.copy()
    changed[3] = 255 - changed[3]
    actions, state = trained.predict(obs, deterministic=True)
    actions_changed, state_changed = trained.predict(changed, deterministic=True)
    others = [0, 1, 2, 4]
    np.testing.assert_array_equal(actions[others], actions_changed[others])
    for a, b in zip(state, state_changed, strict=True):
        np.testing.assert_allclose(a[others], b[others])
    assert not np.allclose(state[1][3], state_changed[1][3])  # z^3 read agent 3's observation
    starts = np.zeros(5)
    _, following = trained.predict(obs, state=state, episode_start=starts, deterministic=True)
    _, following_changed = trained.predict(obs, state=state_changed, episode_start=starts, deterministic=True)
    for agent in others:
        assert not np.allclose(following[0][agent], following_changed[0][agent]), agent  # h^i heard agent 3
    # An episode start forgets the messages.
    _, restarted = trained.predict(obs, state=state_changed, episode_start=np.ones(5), deterministic=True)
    _, fresh = trained.predict(obs, deterministic=True)
    for a, b in zip(restarted, fresh, strict=True):
        np.testing.assert_allclose(a, b)


def _has_grad(module: th.nn.Module) -> bool:
    return any(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in module.parameters())


def test_gradient_routing(trained: MAMBA) -> None:
    policy = trained.policy
    modules = {"world_model": policy.world_model, "actor": policy.actor, "critic": policy.critic}

    def only(name: str) -> None:
        assert _has_grad(modules[name]), name
        assert not any(_has_grad(module) for other, module in modules.items() if other != name), name
        policy.zero_grad(set_to_none=True)

    data = trained.replay_buffer.sample(4, seq_len=5)
    policy.zero_grad(set_to_none=True)
    posterior, loss = trained.world_model_loss(data)
    loss.total.backward()
    only("world_model")
    imagined = trained.imagine(posterior, data.active)
    assert not any(x.requires_grad for x in imagined)  # imagination is data for PPO
    advantages = trained.advantages(imagined)
    logits = policy.actor_logits(imagined.features)
    ppo_actor_loss(logits, imagined.actions, imagined.old_log_probs, advantages).loss.backward()
    only("actor")
    value_loss(policy.values(imagined.features), imagined.returns).backward()
    only("critic")


# --- the algorithm ---------------------------------------------------------------------------------------------


def _adam_steps(optimizer: th.optim.Optimizer) -> int:
    """Steps an Adam optimizer has taken (its first parameter's ``step``)."""
    return int(optimizer.state[optimizer.param_groups[0]["params"][0]]["step"])


def test_world_model_takes_its_steps_for_each_actor_update() -> None:
    # The reference trains its world model on 60 batches for every 4 actor batches of an episode: 15 to one.
    model = tiny_model(seed=0, world_model_gradient_steps=3)
    model.learn(100)
    policy = model.policy
    optimizers = (policy.world_model_optimizer, policy.actor_optimizer, policy.critic_optimizer)
    before = [_adam_steps(optimizer) for optimizer in optimizers]
    model.train(gradient_steps=2, batch_size=model.batch_size)
    world_model, actor, critic = (_adam_steps(optimizer) - start for optimizer, start in zip(optimizers, before, strict=True))
    # Each update: 3 world-model steps, then ppo_epochs passes over the imagined steps (one actor and one critic step
    # per minibatch of ppo_batch_size); 4 starts of 6 steps, 3 imagined steps each: 72 steps, 3 minibatches of 32.
    assert world_model == 2 * 3
    minibatches = math.ceil(model.batch_size * model.seq_len * model.horizon / model.ppo_batch_size)
    assert actor == critic == 2 * model.ppo_epochs * minibatches


def test_learn_logs_every_loss_term_with_callbacks_and_progress_bar(tmp_path) -> None:
    from stable_baselines3.common.callbacks import CheckpointCallback

    model = tiny_model(seed=0)
    # save_freq counts env steps of all copies: 10 of them are 100 agent-steps.
    model.learn(200, progress_bar=True, callback=CheckpointCallback(10, str(tmp_path), name_prefix="mamba"))
    values = model.logger.name_to_value
    for key in ("total", "reconstruction", "reward", "continuation", "kl"):
        assert np.isfinite(values[f"world_model/{key}"]), key
    for key in ("actor_loss", "surrogate", "entropy", "clip_fraction", "approx_kl", "value_loss", "imagined_return"):
        assert np.isfinite(values[f"train/{key}"]), key
    # The entropy weight anneals once per actor step: horizon 3 x 24 starts = 72 imagined steps, 3 minibatches of
    # at most 32, for each of 2 epochs: 6 steps per update.
    assert values["train/ent_coef"] == pytest.approx(1e-3 * 0.99998 ** (6 * model._n_updates), rel=1e-6)
    assert model.ent_coef == pytest.approx(values["train/ent_coef"])
    assert sorted(path.name for path in tmp_path.iterdir()) == ["mamba_100_steps.zip", "mamba_200_steps.zip"]


def test_save_load_same_recurrent_actions(trained: MAMBA, tmp_path) -> None:
    env = tiny_env()
    obs = env.reset()
    actions, state = trained.predict(obs, deterministic=True)
    next_actions, _ = trained.predict(obs, state=state, episode_start=np.zeros(10), deterministic=True)
    trained.save(tmp_path / "mamba")
    loaded = MAMBA.load(tmp_path / "mamba", env=env)
    loaded_actions, loaded_state = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, loaded_actions)
    np.testing.assert_array_equal(
        next_actions, loaded.predict(obs, state=loaded_state, episode_start=np.zeros(10), deterministic=True)[0]
    )
    for key, value in trained.policy.state_dict().items():
        th.testing.assert_close(value, loaded.policy.state_dict()[key])
    for name in ("world_model_optimizer", "actor_optimizer", "critic_optimizer"):
        saved = getattr(trained.policy, name).state_dict()["state"]
        assert len(saved) > 0
        th.testing.assert_close(saved[0]["exp_avg"], getattr(loaded.policy, name).state_dict()["state"][0]["exp_avg"])
    assert loaded.ent_coef == trained.ent_coef and loaded.env_layout == trained.env_layout
    loaded.learn(40, reset_num_timesteps=False)  # a loaded model keeps training


def test_same_seed_same_parameters() -> None:
    params = []
    for _ in range(2):
        model = tiny_model(env=tiny_env(seed=2), seed=2)
        model.learn(150)
        params.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert th.equal(params[0], params[1])


def test_bad_inputs_name_the_argument_and_the_fix(trained: MAMBA) -> None:
    env = tiny_env()
    with pytest.raises(ValueError, match=r"Discrete actions only.*continuous=False"):
        MAMBA("CnnPolicy", tiny_env(continuous=True))
    with pytest.raises(ValueError, match="batch_size must be an int >= 1, got 0"):
        MAMBA("CnnPolicy", env, batch_size=0)
    cases: list[tuple[dict[str, Any], str]] = [
        ({"horizon": 0}, "horizon must be an int >= 1"),
        ({"ppo_epochs": 1.5}, "ppo_epochs must be an int >= 1"),
        ({"ppo_batch_size": 0}, "ppo_batch_size"),
        ({"imagination_batch_size": 0}, "imagination_batch_size"),
        ({"clip_range": 1.5}, r"clip_range must be a float in \[0.0, 1.0\]"),
        ({"ent_coef": -1.0}, "ent_coef must be"),
        ({"ent_coef_decay": 2.0}, "ent_coef_decay"),
        ({"kl_balance": 1.2}, "kl_balance"),
        ({"free_nats": -1.0}, "free_nats"),
        ({"reward_scale": -1.0}, "reward_scale"),
        ({"lam": 2.0}, "lam must be"),
        ({"advantage_normalization": "rank"}, "advantage_normalization must be one of std, none"),
        ({"policy_kwargs": {"world_model_lr": 1e-3}}, r"world_model_learning_rate=\.\.\. to MAMBA itself"),
        ({"policy_kwargs": {**TINY_MAMBA_POLICY, "attention_heads": 3}}, "attention_heads=3 must divide"),
        ({"seq_len": 17}, "longer than an episode"),
        ({"learning_rate": "0.001"}, "learning_rate must be a float or a schedule"),
        ({"mixed_precision": "fast"}, "mixed_precision"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=message):
            MAMBA("CnnPolicy", env, **{**TINY_MAMBA, **kwargs})
    with pytest.raises(ValueError, match='Use "CnnPolicy"'):
        MAMBA("MlpPolicy", env, seq_len=8)
    _, state = trained.predict(tiny_env(n_envs=2).reset())
    with pytest.raises(ValueError, match=r"state must be the \(h, z, a\) tuple .* for these 5 envs.*state=None"):
        trained.predict(tiny_env(n_envs=1).reset(), state=state)
    with pytest.raises(ValueError, match="multiple of n_agents=5"):
        trained.predict(tiny_env(n_envs=1).reset()[:3])


def test_registry_and_hyperparameter_file() -> None:
    spec = get_spec("mamba")
    assert spec.load_class() is MAMBA and not spec.parameter_sharing
    for task, max_cycles in (("pistonball_5", 125), ("cooperative_pong", 900), ("pursuit", 500)):
        env_kwargs, eval_kwargs, algo_kwargs = split_hyperparams(read_hyperparams(spec.hyperparams, task))
        assert env_kwargs == {"n_envs": 4, "frame_stack": 1, "image_size": 64, "max_cycles": max_cycles}
        assert algo_kwargs["policy"] == "CnnPolicy" and set(eval_kwargs) >= {"eval_freq", "n_eval_episodes"}
        check_algo_kwargs(spec, algo_kwargs)


def test_learns_a_cooperative_team_task() -> None:
    # As SB3's test_identity.py: two agents see the same random 4-d vector and are rewarded (1 each) only when
    # both pick the action that matches the sign of its first entry. A random team scores 10 * 1/4 = 2.5 per
    # 10-step episode, a perfect one 10; MAMBA must learn it from its world model alone (PPO on imagined steps).
    # The observations are i.i.d., so imagined states after the first are prior samples of an unpredictable
    # observation: one imagined step from each posterior state (horizon 1) is what this task can teach, and a short
    # discount keeps the bootstrapped values (gamma / (1 - gamma) of the reward) from drowning the reward's signal.
    # Without advantage normalisation (the reference on Flatland) the actors stay near uniform until the reward head
    # has learned (about 500 updates here) instead of collapsing onto the noise of an untrained model.
    env = make_vec_env(VectorTeamEnv, n_envs=2, seed=0)
    model = MAMBA(
        "MlpPolicy", env, seed=0, learning_starts=200, batch_size=32, seq_len=4, buffer_size=5000, train_freq=1,
        gradient_steps=1, world_model_gradient_steps=1,
        learning_rate=3e-4, world_model_learning_rate=4e-3, horizon=1, ppo_epochs=2, ppo_batch_size=512,
        ent_coef=0.03, advantage_normalization="none", gamma=0.5, imagination_batch_size=64,
        policy_kwargs={**TINY_MAMBA_POLICY, "hidden_dim": 32, "n_categoricals": 8, "n_classes": 8, "attention_dim": 32,
                       "attention_dropout": 0.0},
    )  # fmt: skip
    eval_env = make_vec_env(VectorTeamEnv, n_envs=1, seed=100)
    before, _ = evaluate_team_policy(model, eval_env, 20, deterministic=False)
    model.learn(3000)
    returns, _ = evaluate_team_policy(model, eval_env, 20, deterministic=True)
    assert float(before.mean()) < 4.0 and float(returns.mean()) >= 7.5, (float(before.mean()), float(returns.mean()))
