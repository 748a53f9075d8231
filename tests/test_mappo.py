"""MAPPO: GAE, value normalisation and the clipped objectives by hand, the centralised value, SB3 behaviour, bad input."""

import os

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_clwpo import MAPPO, TeamEvalCallback, evaluate_team_policy, make_vec_env
from sb3_clwpo.common.callbacks import StopTrainingOnTeamEpisodes, TeamEpisodeLogger
from sb3_clwpo.experiments.runs.config import read_hyperparams, split_hyperparams
from sb3_clwpo.experiments.runs.registry import get_spec
from sb3_clwpo.experiments.runs.train import check_algo_kwargs
from sb3_clwpo.mappo import MultiAgentRolloutBuffer, ValueNorm
from sb3_clwpo.mappo.losses import clipped_surrogate_loss, clipped_value_loss, minibatch_losses
from tests.conftest import TINY_MAPPO, VectorTeamEnv, tiny_env
from tests.env_helpers import ToyParallelEnv
from tests.test_agent_exits import LeavingTeamEnv

# 2 copies x 16 steps = 32 joint steps per rollout, two minibatches of 16.
ROLLOUT = 16 * 2 * 5  # agent-steps of one rollout of tiny_env (2 copies of pistonball_5)


def _start_rollout(model: MAPPO, callback: BaseCallback | None = None) -> BaseCallback:
    """What ``learn`` does before its first rollout (env reset, callbacks), so a test can call ``collect_rollouts``."""
    return model._setup_learn(10**6, callback)[1]


def _set_value_norm(norm: ValueNorm, mean: float, std: float) -> None:
    """Statistics of a normaliser that has seen returns of mean ``mean`` and standard deviation ``std``."""
    norm.debiasing_term.fill_(0.5)
    norm.running_mean.fill_(0.5 * mean)
    norm.running_mean_sq.fill_(0.5 * (std**2 + mean**2))


# --- equations by hand --------------------------------------------------------------------------------------------


def test_value_norm_by_hand() -> None:
    norm = ValueNorm(beta=0.5)
    norm.update(th.tensor([1.0, 3.0]))  # running: mean 0.5 * 2 = 1, mean sq 0.5 * 5 = 2.5, debias 0.5
    mean, var = norm.mean_var()
    assert (float(mean), float(var)) == (2.0, 1.0)
    th.testing.assert_close(norm.normalize(th.tensor([4.0, 0.0])), th.tensor([2.0, -2.0]))
    norm.update(th.tensor([6.0]))  # running: mean 0.5 + 3 = 3.5, mean sq 1.25 + 18 = 19.25, debias 0.75
    mean, var = norm.mean_var()
    th.testing.assert_close((mean, var), (th.tensor(3.5 / 0.75), th.tensor(19.25 / 0.75 - (3.5 / 0.75) ** 2)))
    x = th.tensor([-3.0, 0.5, 12.0])
    th.testing.assert_close(norm.denormalize(norm.normalize(x)), x)
    # The reference's beta: after one update the debiased statistics are exactly the batch's.
    norm = ValueNorm()
    norm.update(th.tensor([2.0, 4.0, 9.0]))
    th.testing.assert_close(norm.mean_var(), (th.tensor(5.0), th.tensor(101.0 / 3 - 25.0)))
    # Constant returns: the variance floor (1e-2) keeps the scale finite.
    norm = ValueNorm()
    norm.update(th.full((4,), 7.0))
    th.testing.assert_close(norm.normalize(th.tensor(8.0)), th.tensor(10.0))


def test_gae_by_hand_and_joint_minibatches() -> None:
    """One copy of two agents, an episode boundary before step 2; gamma 0.9, lambda 0.5."""
    space = spaces.Box(-1.0, 1.0, (2,), np.float32)
    buffer = MultiAgentRolloutBuffer(3, space, spaces.Discrete(2), "cpu", gae_lambda=0.5, gamma=0.9, n_envs=2, n_agents=2)
    steps = [  # rewards, values (reward units), episode starts
        ([1.0, 0.0], [0.5, 1.0], [1, 1]),
        ([0.0, 2.0], [1.0, 0.0], [0, 0]),
        ([1.0, 1.0], [2.0, 1.0], [1, 1]),
    ]
    for t, (rewards, values, starts) in enumerate(steps):
        obs = np.full((2, 2), t / 10, np.float32)
        value = th.tensor(values)
        buffer.add(obs, np.array([t % 2, 1]), np.array(rewards), np.array(starts), value, th.zeros(2),
                   value_pred=value / 2, active=np.array([1.0, float(t != 1)]))  # fmt: skip
    buffer.compute_returns_and_advantage(last_values=th.tensor([3.0, -1.0]), dones=np.array([False, False]))
    # Agent 0: d2 = 1 + .9 * 3 - 2 = 1.7; d1 = 0 - 1 = -1 (episode ends); d0 = 1 + .9 * 1 - .5 = 1.4, A0 = 1.4 - .45.
    # Agent 1: d2 = 1 - .9 - 1 = -0.9; d1 = 2 - 0 = 2; d0 = 0 + 0 - 1 = -1, A0 = -1 + .45 * 2.
    np.testing.assert_allclose(buffer.advantages, [[0.95, -0.1], [-1.0, 2.0], [1.7, -0.9]], rtol=1e-6)
    np.testing.assert_allclose(buffer.returns, [[1.45, 0.9], [0.0, 2.0], [3.7, 0.1]], rtol=1e-6)
    (batch,) = list(buffer.get(None))
    assert batch.observations.shape == (3, 2, 2) and batch.actions.shape == (3, 2) and batch.actions.dtype == th.int64
    order = batch.observations[:, 0, 0].mul(10).round().long()  # the step of each joint sample
    th.testing.assert_close(batch.returns, th.tensor(buffer.returns)[order])
    th.testing.assert_close(batch.old_values, th.tensor([[0.25, 0.5], [0.5, 0.0], [1.0, 0.5]])[order])
    th.testing.assert_close(batch.active, th.tensor([[1.0, 1.0], [1.0, 0.0], [1.0, 1.0]])[order])
    assert [len(b.returns) for b in buffer.get(2)] == [2, 1]


def test_clipped_objectives_by_hand() -> None:
    ratios = th.tensor([1.5, 0.5, 1.1, 0.7])
    advantages = th.tensor([1.0, 1.0, -1.0, -1.0])
    mask = th.tensor([1.0, 1.0, 1.0, 0.0])  # the last agent has left: not counted
    loss, ratio = clipped_surrogate_loss(ratios.log(), th.zeros(4), advantages, 0.2, mask)
    # min(r A, clip(r) A): 1.2, 0.5, -1.1 (and -0.8, masked out)
    th.testing.assert_close(loss, th.tensor(-(1.2 + 0.5 - 1.1) / 3))
    th.testing.assert_close(ratio, ratios)

    values, old, targets = th.tensor([1.0, 0.0, 1.0]), th.tensor([0.5, 0.0, 0.5]), th.tensor([0.0, 20.0, 2.0])
    ones = th.ones(3)
    # Errors: -1 (clipped value 0.7: -0.7), 20 (Huber: 10 * (20 - 5) = 150), 1 (clipped value 0.7: 1.3 -> 0.845 wins).
    th.testing.assert_close(clipped_value_loss(values, old, targets, 0.2, 10.0, ones), th.tensor((0.5 + 150 + 0.845) / 3))
    th.testing.assert_close(clipped_value_loss(values, old, targets, None, 10.0, ones), th.tensor((0.5 + 150 + 0.5) / 3))
    th.testing.assert_close(clipped_value_loss(values, old, targets, 0.2, None, ones), th.tensor((0.5 + 200 + 0.845) / 3))


# --- the rollout --------------------------------------------------------------------------------------------------


def test_gae_reads_denormalised_values() -> None:
    model = MAPPO("MlpPolicy", make_vec_env(VectorTeamEnv, n_envs=2, seed=0), n_steps=8, seed=0)
    _set_value_norm(model.policy.value_norm, mean=10.0, std=2.0)
    model.collect_rollouts(model.env, _start_rollout(model), model.rollout_buffer, model.n_steps)
    buffer = model.rollout_buffer
    np.testing.assert_allclose(buffer.values, 10.0 + 2.0 * buffer.value_preds, rtol=1e-5)
    np.testing.assert_allclose(buffer.returns - buffer.advantages, buffer.values, rtol=1e-5)
    assert np.abs(buffer.values).min() > 2.0  # reward units, not the network's normalised scale


class _Record(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.steps: list[tuple[np.ndarray, list[dict]]] = []

    def _on_step(self) -> bool:
        self.steps.append((np.array(self.locals["rewards"]), [dict(info) for info in self.locals["infos"]]))
        return True


@pytest.mark.parametrize("terminated", [False, True])
def test_time_limits_bootstrap_with_the_joint_terminal_value(terminated: bool) -> None:
    # Agent 0 reports termination at step 3: then the team's end is a termination, not a time limit.
    env = make_vec_env(lambda: ToyParallelEnv(episode_len=3, agent_0_ends_at=3 if terminated else None), n_envs=2, seed=0)
    model = MAPPO("MlpPolicy", env, n_steps=4, gamma=0.9, seed=0)
    _set_value_norm(model.policy.value_norm, mean=3.0, std=2.0)
    record = _Record()
    model.collect_rollouts(model.env, _start_rollout(model, record), model.rollout_buffer, model.n_steps)
    rewards = model.rollout_buffer.rewards
    raw, infos = record.steps[2]  # the episodes end on the third step
    assert all(info.get("TimeLimit.truncated") is not terminated for info in infos)
    for step in (0, 1, 3):
        np.testing.assert_array_equal(rewards[step], record.steps[step][0])
    if terminated:
        np.testing.assert_array_equal(rewards[2], raw)
        return
    for copy in range(2):
        joint = th.tensor(np.stack([infos[copy * 2 + agent]["terminal_observation"] for agent in range(2)]))[None]
        assert float(joint.min()) == 1.0  # the terminal observation, not the next episode's first one
        with th.no_grad():
            value = model.policy.value_norm.denormalize(model.policy.predict_values(joint))[0].numpy()
        np.testing.assert_allclose(rewards[2, copy * 2 : copy * 2 + 2], raw[copy * 2 : copy * 2 + 2] + 0.9 * value, rtol=1e-5)


def test_centralised_value_reads_every_agent_and_the_actor_only_its_own() -> None:
    model = MAPPO("CnnPolicy", tiny_env(n_envs=1), **TINY_MAPPO)
    policy = model.policy
    obs = th.as_tensor(model.env.reset()).reshape(1, 5, *model.observation_space.shape)  # type: ignore[union-attr, misc]
    changed = obs.clone()
    changed[0, 3] = 255 - changed[0, 3]  # agent 3 sees something else
    with th.no_grad():
        logits, logits_changed = policy.distribution(obs).logits, policy.distribution(changed).logits  # type: ignore[attr-defined]
        values, values_changed = policy.predict_values(obs), policy.predict_values(changed)
    others = [0, 1, 2, 4]
    assert th.equal(logits[0, others], logits_changed[0, others])  # decentralised actor: only agent 3's own changes
    assert not th.allclose(logits[0, 3], logits_changed[0, 3])
    assert (values[0] - values_changed[0]).abs().min() > 1e-6  # every agent's value reads agent 3's observation
    # Same joint observation, different agents: the one-hot id tells their values and policies apart.
    same = obs[:, :1].expand(1, 5, *obs.shape[2:])
    with th.no_grad():
        assert policy.predict_values(same)[0].unique().numel() == 5
        assert policy.distribution(same).logits[0].unique(dim=0).shape[0] == 5  # type: ignore[attr-defined]
    # predict gives each agent the action of its own distribution.
    actions, _ = model.predict(obs.reshape(5, *obs.shape[2:]).numpy(), deterministic=True)
    np.testing.assert_array_equal(actions, logits[0].argmax(-1).numpy())


def test_gradients_reach_only_their_own_network() -> None:
    """Separate encoders (the reference's, ``MlpPolicy``'s default): each loss trains only its own network."""
    kwargs = {**TINY_MAPPO, "policy_kwargs": {**TINY_MAPPO["policy_kwargs"], "share_features_extractor": False}}
    model = MAPPO("CnnPolicy", tiny_env(), seed=0, **kwargs)
    model.learn(ROLLOUT)
    policy = model.policy
    actor, value = policy.actor_parameters(), policy.value_parameters()
    assert {id(p) for p in actor}.isdisjoint(id(p) for p in value)
    assert {id(p) for p in actor} | {id(p) for p in value} == {id(p) for p in policy.parameters()}
    batch = next(model.rollout_buffer.get(16))
    losses = minibatch_losses(policy, batch, 0.2, 0.2, (0.0, 1.0), True, 10.0, 0.01, 1.0)
    actor_terms = losses["policy_gradient_loss"] + losses["entropy_loss"]
    assert all(g is None for g in th.autograd.grad(actor_terms, value, retain_graph=True, allow_unused=True))
    assert all(g is None for g in th.autograd.grad(losses["value_loss"], actor, retain_graph=True, allow_unused=True))
    actor_grads = th.autograd.grad(actor_terms, actor, retain_graph=True, allow_unused=True)
    value_grads = th.autograd.grad(losses["value_loss"], value, allow_unused=True)
    for grads in (actor_grads, value_grads):  # ... and each reaches its encoder's first convolution
        assert grads[0] is not None and float(grads[0].abs().sum()) > 0
    # An update moves both networks.
    before_actor, before_value = [p.detach().clone() for p in actor], [p.detach().clone() for p in value]
    model.train()
    assert not th.equal(before_actor[0], actor[0]) and not th.equal(before_value[0], value[0])


def test_a_shared_encoder_learns_from_both_losses() -> None:
    """``CnnPolicy``'s shared encoder, stepped with the actor, whose gradient holds the value loss too."""
    model = MAPPO("CnnPolicy", tiny_env(), seed=0, **TINY_MAPPO)
    model.learn(ROLLOUT)
    policy = model.policy
    assert policy.share_features_extractor  # the default for images
    vector = MAPPO("MlpPolicy", make_vec_env(VectorTeamEnv, n_envs=2, seed=0), n_steps=8, seed=0)
    assert not vector.policy.share_features_extractor and vector.policy.value_encoder is not None
    assert policy.value_encoder is None and not any(key.startswith("value_encoder") for key in policy.state_dict())
    encoder, actor_head, value_head = (
        list(m.parameters()) for m in (policy.actor_encoder, policy.actor_net, policy.value_net)
    )
    assert {id(p) for p in policy.actor_parameters()} == {id(p) for p in encoder + actor_head}
    assert {id(p) for p in policy.value_parameters()} == {id(p) for p in value_head}
    batch = next(model.rollout_buffer.get(16))
    losses = minibatch_losses(policy, batch, 0.2, 0.2, (0.0, 1.0), True, 10.0, 0.01, 1.0)
    actor_terms = losses["policy_gradient_loss"] + losses["entropy_loss"]
    assert all(g is None for g in th.autograd.grad(actor_terms, value_head, retain_graph=True, allow_unused=True))
    assert all(g is None for g in th.autograd.grad(losses["value_loss"], actor_head, retain_graph=True, allow_unused=True))
    for loss in (actor_terms, losses["value_loss"]):  # both reach the shared encoder's first convolution
        assert float(th.autograd.grad(loss, encoder[0], retain_graph=True)[0].abs().sum()) > 0
    # The value reads the same features the actor does: the same numbers as the separate passes.
    obs = batch.observations
    with th.no_grad():
        values, log_prob, _ = policy.evaluate_actions(obs, batch.actions)
        th.testing.assert_close(values, policy.predict_values(obs))
        th.testing.assert_close(log_prob, policy.distribution(obs).log_prob(batch.actions))
    before = [p.detach().clone() for p in encoder]
    model.train()
    assert not th.equal(before[0], encoder[0])


def test_departed_agents_are_masked_out_of_the_losses() -> None:
    env = make_vec_env(lambda: LeavingTeamEnv(max_cycles=5), n_envs=1, seed=0)
    model = MAPPO("MlpPolicy", env, n_steps=6, seed=0).learn(18)
    # Observations: reset, after steps 1..4 (b gone after 2, c after 3), then the next episode's reset.
    assert model.rollout_buffer.active.tolist() == [[1, 1, 1], [1, 1, 1], [1, 0, 1], [1, 0, 0], [1, 0, 0], [1, 1, 1]]
    assert model._episode_num == 1 and len(model.ep_info_buffer) == 1
    (batch,) = list(model.rollout_buffer.get(None))
    inactive = batch.active == 0
    perturbed = batch._replace(
        advantages=batch.advantages.masked_fill(inactive, 1e3), returns=batch.returns.masked_fill(inactive, -1e3)
    )
    with th.no_grad():
        losses = minibatch_losses(model.policy, batch, 0.2, 0.2, (0.0, 1.0), True, 10.0, 0.01, 1.0)
        perturbed_losses = minibatch_losses(model.policy, perturbed, 0.2, 0.2, (0.0, 1.0), True, 10.0, 0.01, 1.0)
    for key in ("policy_gradient_loss", "value_loss", "entropy_loss"):
        th.testing.assert_close(losses[key], perturbed_losses[key])


def test_agents_may_have_their_own_weights() -> None:
    model = MAPPO("MlpPolicy", make_vec_env(VectorTeamEnv, n_envs=2, seed=0), n_steps=8,
                  policy_kwargs={"share_agent_params": False}, seed=0)  # fmt: skip
    assert model.policy.actor_net[0].weight.shape[0] == 2 and model.policy.value_net[0].weight.shape[0] == 2
    shared = MAPPO("MlpPolicy", make_vec_env(VectorTeamEnv, n_envs=2, seed=0), n_steps=8, seed=0)
    assert shared.policy.actor_net[0].weight.shape[0] == 1
    model.learn(64)
    assert model.predict(model.env.reset(), deterministic=True)[0].shape == (4,)  # type: ignore[union-attr]


# --- SB3 behaviour ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("continuous", [False, True])
def test_save_load_same_actions_and_state(continuous: bool, tmp_path) -> None:
    env = tiny_env(continuous=continuous)
    model = MAPPO("CnnPolicy", env, seed=1, **TINY_MAPPO)
    model.learn(2 * ROLLOUT)
    assert float(model.policy.value_norm.debiasing_term) > 0
    obs = env.reset()
    actions = model.predict(obs, deterministic=True)[0]
    if continuous:
        assert actions.shape == (10, 1) and np.all(np.abs(actions) <= 1.0)
    else:
        assert actions.shape == (10,)
    model.save(tmp_path / "model")
    loaded = MAPPO.load(tmp_path / "model", env=env)
    np.testing.assert_array_equal(actions, loaded.predict(obs, deterministic=True)[0])
    for key, value in model.policy.state_dict().items():  # value normaliser statistics included
        th.testing.assert_close(value, loaded.policy.state_dict()[key])
    assert "value_norm.running_mean" in loaded.policy.state_dict()
    for name in ("actor_optimizer", "value_optimizer"):
        saved, restored = getattr(model.policy, name).state_dict(), getattr(loaded.policy, name).state_dict()
        assert len(saved["state"]) > 0
        th.testing.assert_close(saved["state"][0]["exp_avg"], restored["state"][0]["exp_avg"])
    assert loaded.env_layout == model.env_layout and loaded.batch_size == 16
    no_env = MAPPO.load(tmp_path / "model")
    np.testing.assert_array_equal(actions, no_env.predict(obs, deterministic=True)[0])
    loaded.learn(ROLLOUT, reset_num_timesteps=False)
    assert loaded.num_timesteps == 3 * ROLLOUT


def test_same_seed_same_parameters() -> None:
    def train(seed: int) -> th.Tensor:
        model = MAPPO("CnnPolicy", tiny_env(seed=seed), seed=seed, **TINY_MAPPO)
        model.learn(2 * ROLLOUT)
        return th.cat([t.detach().flatten().float() for t in model.policy.state_dict().values()])

    first = train(3)
    assert th.equal(first, train(3))
    assert not th.equal(first, train(4))


class _CountDones(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.agent_dones = 0
        self.lengths: list[int] = []

    def _on_step(self) -> bool:
        self.agent_dones += int(self.locals["dones"].sum())
        self.lengths += [info["episode"]["l"] for info in self.locals["infos"] if "episode" in info]
        return True


def test_episodes_are_counted_per_team() -> None:
    model = MAPPO("CnnPolicy", tiny_env(), **TINY_MAPPO)
    counter = _CountDones()
    model.learn(3 * ROLLOUT, callback=counter)  # 48 steps of each copy: at least 3 episodes of 15 steps
    team_episodes = counter.agent_dones // 5
    assert team_episodes >= 6
    assert model._episode_num == team_episodes  # SB3 would count agent_dones (5x more)
    assert [info["l"] for info in model.ep_info_buffer] == counter.lengths
    assert len(counter.lengths) == team_episodes


def test_logger_records_losses(tmp_path) -> None:
    model = MAPPO("CnnPolicy", tiny_env(), **TINY_MAPPO)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(3 * ROLLOUT, log_interval=1)
    progress = pd.read_csv(tmp_path / "progress.csv")
    for column in ("train/value_loss", "train/policy_gradient_loss", "train/entropy_loss", "train/approx_kl",
                   "train/clip_fraction", "train/value_norm_std", "rollout/ep_len_mean", "rollout/ep_rew_mean"):  # fmt: skip
        assert column in progress.columns
    lengths = progress["rollout/ep_len_mean"].dropna()
    assert len(lengths) > 0 and lengths.between(1, 15).all()


def test_callbacks_progress_bar_checkpoint_eval_and_episode_log(tmp_path) -> None:
    eval_env = tiny_env(n_envs=1, seed=9)
    callbacks = [
        CheckpointCallback(save_freq=20, save_path=str(tmp_path / "ckpt"), name_prefix="mappo"),
        TeamEvalCallback(
            eval_env, n_eval_episodes=2, eval_freq=20, log_path=str(tmp_path), best_model_save_path=str(tmp_path)
        ),
        TeamEpisodeLogger(str(tmp_path / "episodes.csv")),
        StopTrainingOnTeamEpisodes(6),
    ]
    model = MAPPO("CnnPolicy", tiny_env(), seed=0, **TINY_MAPPO)
    model.learn(10_000, callback=callbacks, progress_bar=True)
    n_episodes = callbacks[-1].n_episodes  # type: ignore[attr-defined]
    assert n_episodes in (6, 7) and model.num_timesteps < 10_000
    assert len(os.listdir(tmp_path / "ckpt")) >= 1 and (tmp_path / "best_model.zip").exists()
    evaluations = np.load(tmp_path / "evaluations.npz")
    assert evaluations["results"].shape == (len(evaluations["timesteps"]), 2)
    log = pd.read_csv(tmp_path / "episodes.csv")
    assert log["episode"].tolist() == list(range(1, n_episodes + 1)) and log["steps"].between(1, 15).all()


class _Interrupt(BaseCallback):
    def _on_step(self) -> bool:
        if self.n_calls == 20:
            raise KeyboardInterrupt
        return True


def test_keyboard_interrupt_leaves_a_savable_model(tmp_path) -> None:
    env = tiny_env()
    model = MAPPO("CnnPolicy", env, **TINY_MAPPO)
    with pytest.raises(KeyboardInterrupt):
        model.learn(10_000, callback=_Interrupt(), progress_bar=True)
    model.save(tmp_path / "interrupted")
    loaded = MAPPO.load(tmp_path / "interrupted", env=env)
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_nan_loss_raises_clear_error() -> None:
    model = MAPPO("CnnPolicy", tiny_env(), **TINY_MAPPO)
    model.learn(ROLLOUT)
    model.rollout_buffer.advantages[:] = np.nan
    with pytest.raises(FloatingPointError, match="Loss 'loss' is nan"):
        model.train()


def test_bad_input_errors_name_the_argument_and_the_fix(tmp_path) -> None:
    env = tiny_env()
    with pytest.raises(TypeError, match="single-agent"):
        MAPPO("CnnPolicy", gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="multi-agent layout"):
        MAPPO("MlpPolicy", DummyVecEnv([lambda: gym.make("CartPole-v1")]))
    with pytest.raises(TypeError, match="make_vec_env"):
        MAPPO("CnnPolicy", "pistonball_5")
    with pytest.raises(ValueError, match='Use "CnnPolicy"'):
        MAPPO("MlpPolicy", env)
    with pytest.raises(ValueError, match='Use "MlpPolicy"'):
        MAPPO("CnnPolicy", make_vec_env(VectorTeamEnv, n_envs=1))
    divide = r"batch_size=7 \(joint steps\) must divide n_steps \* n_copies = 16 \* 2 = 32.*Use batch_size=4"
    with pytest.raises(ValueError, match=divide):
        MAPPO("CnnPolicy", env, n_steps=16, batch_size=7)
    with pytest.raises(ValueError, match=r"batch_size=64 .* Use batch_size=32"):
        MAPPO("CnnPolicy", env, n_steps=16, batch_size=64)
    for kwargs, match in [
        ({"n_steps": 0}, "n_steps must be an int > 0"),
        ({"n_epochs": 2.5}, "n_epochs must be an int > 0"),
        ({"batch_size": True}, "batch_size must be an int > 0 or None"),
        ({"clip_range": 0.0}, "clip_range must be a finite number > 0"),
        ({"clip_range_vf": -1.0}, "clip_range_vf must be a finite number > 0 or None"),
        ({"max_grad_norm": None}, "max_grad_norm must be a finite number > 0"),
        ({"gae_lambda": 1.5}, "gae_lambda"),
        ({"learning_rate": "0.001"}, "learning_rate must be a float or a schedule"),
        ({"mixed_precision": "yes"}, "mixed_precision must be 'auto', True or False"),
    ]:
        with pytest.raises(ValueError, match=match):
            MAPPO("CnnPolicy", env, **kwargs)
    with pytest.raises(TypeError, match="rollout_buffer_class must be MultiAgentRolloutBuffer"):
        MAPPO("CnnPolicy", env, rollout_buffer_class=RolloutBuffer)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="policy must be one of 'CnnPolicy', 'MlpPolicy' or a policy class"):
        MAPPO("cnn", env, **TINY_MAPPO)
    model = MAPPO("CnnPolicy", env, **TINY_MAPPO)
    with pytest.raises(ValueError, match="total_timesteps must be a finite number >= 0"):
        model.learn(-1)
    with pytest.raises(ValueError, match="a multiple of n_agents=5"):
        model.predict(env.reset()[:3])
    model.save(tmp_path / "model")
    with pytest.raises(ValueError, match="task is 'pistonball_6'"):
        MAPPO.load(tmp_path / "model", env=tiny_env("pistonball_6"))
    with pytest.raises(ValueError, match="does not match the model"):
        model.set_env(tiny_env("cooperative_pong", n_envs=1))
    # Another copy count: batch_size=32 does not divide 16 * 3 joint steps; the error says what to pass to load.
    MAPPO("CnnPolicy", env, n_steps=16, batch_size=32).save(tmp_path / "batch_32")
    with pytest.raises(ValueError, match=r"batch_size=32 .* Use batch_size=24"):
        MAPPO.load(tmp_path / "batch_32", env=tiny_env(n_envs=3))
    assert MAPPO.load(tmp_path / "batch_32", env=tiny_env(n_envs=3), batch_size=24).n_copies == 3
    (tmp_path / "corrupted.zip").write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="corrupted"):
        MAPPO.load(tmp_path / "corrupted.zip")


def test_registry_and_hyperparameter_file() -> None:
    spec = get_spec("mappo")
    assert spec.load_class() is MAPPO and not spec.parameter_sharing
    for task, max_cycles in (("pistonball_5", 125), ("cooperative_pong", 900)):
        env_kwargs, eval_kwargs, algo_kwargs = split_hyperparams(read_hyperparams(spec.hyperparams, task))
        assert env_kwargs == {"n_envs": 4, "frame_stack": 2, "image_size": 64, "max_cycles": max_cycles}
        assert algo_kwargs["policy"] == "CnnPolicy" and set(eval_kwargs) >= {"eval_freq", "n_eval_episodes"}
        check_algo_kwargs(spec, algo_kwargs)


# --- learning -----------------------------------------------------------------------------------------------------


def test_learns_a_cooperative_task() -> None:
    """Both agents must pick the action that matches the sign of obs[0]: random policies get 2.5 of 10 per episode."""
    env = make_vec_env(VectorTeamEnv, n_envs=4, seed=0)
    model = MAPPO(
        "MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=5, learning_rate=1e-3, seed=0,
        policy_kwargs={"features_dim": 32, "net_arch": [32]},
    )  # fmt: skip
    eval_env = make_vec_env(VectorTeamEnv, n_envs=1, seed=100)
    before, _ = evaluate_team_policy(model, eval_env, n_eval_episodes=10, deterministic=False)
    model.learn(16_000)
    returns, _ = evaluate_team_policy(model, eval_env, n_eval_episodes=10)
    assert before.mean() < 4.0 and returns.mean() >= 9.0, (before.mean(), returns.mean())
