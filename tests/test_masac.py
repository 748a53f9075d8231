"""MASAC: learning runs, equations (Eq. 2-5), gradient routing, SB3 behaviour and bad input."""

import os

import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure

from sb3_clwpo import MASAC, TeamEvalCallback, evaluate_team_policy
from sb3_clwpo.common.callbacks import StopTrainingOnTeamEpisodes, TeamEpisodeLogger
from sb3_clwpo.common.distributions import CategoricalHead
from sb3_clwpo.common.soft_actor_critic import action_gap, soft_critic_loss, soft_state_value, soft_td_target
from tests.conftest import tiny_env


def test_soft_state_value_discrete_and_continuous_by_hand() -> None:
    q = th.tensor([[[1.0, 2.0], [0.5, -1.0]]])  # (B=1, n=2, A=2)
    probs = th.tensor([[[0.25, 0.75], [0.5, 0.5]]])
    alpha = th.tensor([0.1, 1.0])
    v = soft_state_value(q, alpha, probs.log(), probs)
    expected = [
        0.25 * (1.0 - 0.1 * np.log(0.25)) + 0.75 * (2.0 - 0.1 * np.log(0.75)),
        0.5 * (0.5 - np.log(0.5)) + 0.5 * (-1.0 - np.log(0.5)),
    ]
    th.testing.assert_close(v, th.tensor([expected], dtype=th.float32))
    v_cont = soft_state_value(th.tensor([[1.0, 2.0]]), alpha, th.tensor([[-1.0, 0.5]]))
    th.testing.assert_close(v_cont, th.tensor([[1.1, 1.5]]))


def test_action_gap_by_hand() -> None:
    q = th.tensor([[[1.0, 3.0, 2.0], [0.5, 0.5, 0.5]], [[-1.0, 0.0, 4.0], [2.0, 1.0, 0.0]]])  # (B=2, n=2, A=3)
    weights = th.tensor([[1.0, 1.0], [0.0, 1.0]])  # agent 0 of row 1 does not count
    assert action_gap(q, weights) == pytest.approx((2.0 + 0.0 + 2.0) / 3)
    assert np.isnan(action_gap(q[..., 0], weights))  # continuous actions: one Q per state, no gap


def test_soft_td_target_bootstraps_unless_terminated() -> None:
    rewards = th.tensor([[1.0, 2.0], [1.0, 2.0]])
    next_v = th.tensor([[10.0, 20.0], [10.0, 20.0]])
    y = soft_td_target(rewards, th.tensor([0.0, 1.0]), 0.9, next_v)
    th.testing.assert_close(y, th.tensor([[10.0, 20.0], [1.0, 2.0]]))


def test_soft_critic_loss_by_hand() -> None:
    # Two critics that return fixed Q of every own action; the loss reads the taken action's Q of each, against y.
    q = [th.tensor([[[1.0, 2.0, 3.0], [0.0, 1.0, 0.0]]], requires_grad=True), th.tensor([[[2.0, 2.0, 2.0], [1.0, 1.0, 1.0]]])]
    actions, target = th.tensor([[2, 1]]), th.tensor([[1.0, 3.0]], requires_grad=True)
    valid = th.tensor([[1.0, 0.0]])  # agent 1's transition does not count
    loss, mean_q = soft_critic_loss(CategoricalHead(3), lambda *args, **kwargs: q, th.zeros(1, 4), actions, target, valid)
    assert float(loss) == pytest.approx(0.5 * (3.0 - 1.0) ** 2 + 0.5 * (2.0 - 1.0) ** 2)
    assert float(mean_q) == pytest.approx((3.0 + 1.0) / 2)
    loss.backward()
    assert target.grad is None  # the target is a regression target: no gradient through it
    assert q[0].grad is not None and float(q[0].grad[0, 0, 2]) == pytest.approx(2.0)
    assert float(q[0].grad[0, 1].abs().sum()) == 0.0


def test_critic_input_layout(tiny_kwargs) -> None:
    kwargs = tiny_kwargs(MASAC)
    kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), "critic_type": "joint"}
    model = MASAC("CnnPolicy", tiny_env(n_envs=1), **kwargs)
    critic = model.policy.critic
    features = th.arange(5 * 16, dtype=th.float32).reshape(1, 5 * 16)  # joint state: all agents' features
    actions = th.nn.functional.one_hot(th.tensor([[0, 1, 2, 0, 1]]), 3).float()
    x = critic.critic_input(features, actions, None)
    assert x.shape == (1, 5, 5 * 16 + 5 * 3 + 5)
    for agent in range(5):
        th.testing.assert_close(x[0, agent, :80], features[0])
        acts = x[0, agent, 80:95].reshape(5, 3)
        assert float(acts[agent].abs().sum()) == 0.0  # own slot empty for discrete critics
        others = [j for j in range(5) if j != agent]
        th.testing.assert_close(acts[others], actions[0, others])
        th.testing.assert_close(x[0, agent, 95:], th.eye(5)[agent])
    own = actions.flip(1)
    x_own = critic.critic_input(features, actions, own)
    th.testing.assert_close(x_own[0, 2, 80:95].reshape(5, 3)[2], own[0, 2])


@pytest.mark.parametrize("continuous", [False, True])
def test_learn_discrete_and_continuous(continuous: bool, tiny_kwargs) -> None:
    env = tiny_env(continuous=continuous)
    model = MASAC("CnnPolicy", env, seed=0, **tiny_kwargs(MASAC))
    model.learn(200)
    assert model._n_updates > 0
    actions, state = model.predict(env.reset(), deterministic=True)
    assert state is None
    assert actions.shape == ((env.num_envs,) if not continuous else (env.num_envs, 1))
    if continuous:
        assert np.all(np.abs(actions) <= 1.0)


def test_pursuit_grid_with_cnn_and_mlp_policies(tiny_kwargs) -> None:
    env = tiny_env("pursuit", n_envs=1, max_cycles=20)
    for policy in ("CnnPolicy", "MlpPolicy"):
        model = MASAC(policy, env, **tiny_kwargs(MASAC))
        model.learn(130)
        assert model.policy.encoder.__class__.__name__ == ("AgentGridCNN" if policy == "CnnPolicy" else "AgentMLPEncoder")


class _CountDones(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.agent_dones = 0
        self.lengths: list[int] = []

    def _on_step(self) -> bool:
        self.agent_dones += int(self.locals["dones"].sum())
        self.lengths += [info["episode"]["l"] for info in self.locals["infos"] if "episode" in info]
        return True


def test_episodes_are_counted_per_team(env, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", env, **tiny_kwargs(MASAC))
    counter = _CountDones()
    model.learn(2 * 5 * 15 * 3, callback=counter)  # at least 3 episodes of both copies with max_cycles=15
    team_episodes = counter.agent_dones // 5
    assert team_episodes >= 6
    assert model._episode_num == team_episodes  # SB3 alone would count agent_dones (5x more)
    assert [info["l"] for info in model.ep_info_buffer] == counter.lengths
    assert len(counter.lengths) == team_episodes


def test_gradients_route_as_in_the_paper(env, tiny_kwargs) -> None:
    """Actor loss never touches encoder or critics; critic loss never touches actors."""
    model = MASAC("CnnPolicy", env, **tiny_kwargs(MASAC))
    model.learn(100)
    policy = model.policy

    def snapshot(module: th.nn.Module) -> list[th.Tensor]:
        return [p.detach().clone() for p in module.parameters()]

    def changed(before: list[th.Tensor], module: th.nn.Module) -> bool:
        return any(not th.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))

    enc, actor, critic = snapshot(policy.encoder), snapshot(policy.actor), snapshot(policy.critic)
    policy.critic_optimizer.step = lambda *args, **kwargs: None  # type: ignore[method-assign]
    model.train(gradient_steps=2, batch_size=8)
    assert changed(actor, policy.actor)
    assert not changed(enc, policy.encoder) and not changed(critic, policy.critic)
    del policy.critic_optimizer.step
    policy.actor_optimizer.step = lambda *args, **kwargs: None  # type: ignore[method-assign]
    actor = snapshot(policy.actor)
    model.train(gradient_steps=2, batch_size=8)
    assert not changed(actor, policy.actor)
    assert changed(enc, policy.encoder) and changed(critic, policy.critic)


def test_temperature_per_agent_moves_towards_target_entropy(env, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", env, ent_coef="auto_0.5", target_entropy=10.0, **tiny_kwargs(MASAC))
    assert model.log_ent_coef.shape == (5,)
    model.learn(150)
    # The target entropy exceeds log(3), so every agent's temperature must rise.
    assert bool((model.log_ent_coef.exp() > 0.5).all())
    fixed = MASAC("CnnPolicy", env, ent_coef=0.2, **tiny_kwargs(MASAC))
    fixed.learn(100)
    th.testing.assert_close(fixed.log_ent_coef.exp(), th.full((5,), 0.2))


def test_same_seed_same_parameters(tiny_kwargs) -> None:
    params = []
    for _ in range(2):
        model = MASAC("CnnPolicy", tiny_env(seed=3), seed=3, **tiny_kwargs(MASAC))
        model.learn(150)
        params.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert th.equal(params[0], params[1])
    other = MASAC("CnnPolicy", tiny_env(seed=4), seed=4, **tiny_kwargs(MASAC))
    other.learn(150)
    assert not th.equal(params[0], th.cat([p.detach().flatten() for p in other.policy.parameters()]))


def test_logger_records_losses(env, tmp_path, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", env, **tiny_kwargs(MASAC))
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(2 * 5 * 15 * 2, log_interval=1)
    progress = pd.read_csv(tmp_path / "progress.csv")
    for column in ("train/critic_loss", "train/actor_loss", "train/ent_coef", "rollout/ep_len_mean", "rollout/ep_rew_mean"):
        assert column in progress.columns
    assert (progress["train/q_action_gap"].dropna() >= 0).all() and progress["train/q_action_gap"].notna().any()
    # Team episodes last at most max_cycles=15 steps (per-agent counting would not change this, the
    # episode count test covers that); a real mean is logged.
    lengths = progress["rollout/ep_len_mean"].dropna()
    assert len(lengths) > 0 and lengths.between(1, 15).all()


def test_callbacks_progress_bar_checkpoint_eval_and_episode_log(env, tmp_path, tiny_kwargs) -> None:
    eval_env = tiny_env(n_envs=1, seed=9)
    callbacks = [
        CheckpointCallback(save_freq=20, save_path=str(tmp_path / "ckpt"), name_prefix="masac"),
        TeamEvalCallback(
            eval_env, n_eval_episodes=2, eval_freq=20, log_path=str(tmp_path), best_model_save_path=str(tmp_path)
        ),
        TeamEpisodeLogger(str(tmp_path / "episodes.csv")),
        StopTrainingOnTeamEpisodes(4),
    ]
    model = MASAC("CnnPolicy", env, seed=0, **tiny_kwargs(MASAC))
    model.learn(10_000, callback=callbacks, progress_bar=True)
    # Stopped by team episodes, not at 10_000 steps: 4, or 5 when both copies end on the step of the 4th.
    n_episodes = callbacks[-1].n_episodes
    assert n_episodes in (4, 5) and model.num_timesteps < 10_000
    assert len(os.listdir(tmp_path / "ckpt")) >= 1
    evaluations = np.load(tmp_path / "evaluations.npz")
    assert evaluations["results"].shape == (len(evaluations["timesteps"]), 2)
    assert np.all((evaluations["ep_lengths"] >= 1) & (evaluations["ep_lengths"] <= 15))
    assert (tmp_path / "best_model.zip").exists()
    log = pd.read_csv(tmp_path / "episodes.csv")
    assert list(log.columns) == ["episode", "steps", "team_return", "env_steps", "wall_seconds"]
    assert log["episode"].tolist() == list(range(1, n_episodes + 1)) and log["steps"].between(1, 15).all()


def test_eval_env_of_another_task_or_size_is_refused_before_training(env, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", env, seed=0, **tiny_kwargs(MASAC))
    for eval_env, field in ((tiny_env("cooperative_pong", n_envs=1), "task"), (tiny_env(n_envs=1, image_size=40), "obs")):
        with pytest.raises(ValueError, match=rf"eval_env does not match the model: {field}.*make_vec_env\('pistonball_5'"):
            model.learn(100, callback=TeamEvalCallback(eval_env, eval_freq=1))
        assert model.num_timesteps == 0  # refused when learn starts, not at the first evaluation
    with pytest.raises(ValueError, match="n_eval_episodes must be an int >= 1, got 0"):
        evaluate_team_policy(model, tiny_env(n_envs=1), n_eval_episodes=0)


def test_nan_loss_raises_clear_error(env, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", env, **tiny_kwargs(MASAC))
    model.learn(100)
    model.replay_buffer.rewards[:] = np.nan
    with pytest.raises(FloatingPointError, match="critic_loss"):
        model.train(gradient_steps=1, batch_size=8)


class _Interrupt(BaseCallback):
    def _on_step(self) -> bool:
        if self.n_calls == 60:
            raise KeyboardInterrupt
        return True


def test_keyboard_interrupt_leaves_a_savable_model(env, tmp_path, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", env, **tiny_kwargs(MASAC))
    with pytest.raises(KeyboardInterrupt):
        model.learn(10_000, callback=_Interrupt(), progress_bar=True)
    assert model.num_timesteps == 60 * env.num_envs
    model.save(tmp_path / "interrupted")
    loaded = MASAC.load(tmp_path / "interrupted", env=env)
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(50, reset_num_timesteps=False)
