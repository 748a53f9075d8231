"""``experiments probe``: report numbers of tiny CLWPO / MASAC runs, game-state readers, ridge read-outs, errors."""

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml

from sb3_clwpo import CLWPO
from sb3_clwpo.experiments.__main__ import main
from sb3_clwpo.experiments.probe import state as probe_state
from sb3_clwpo.experiments.probe.probe import (
    Episode,
    agent_correlations,
    clwpo_inputs,
    correlation,
    discounted_returns,
    episode_intervals,
    format_report,
    load_run,
    masac_inputs,
    play,
    probe,
    probe_env,
    report_path,
    soft_returns,
)
from sb3_clwpo.experiments.probe.return_ceiling import rebuild, return_ceiling
from sb3_clwpo.experiments.probe.state import ridge_r2, screen_width, state_reader
from sb3_clwpo.experiments.runs.train import train
from tests.conftest import TINY_CLWPO, TINY_MASAC, TINY_TRAIN, tiny_env

# Evaluations would only slow the probe's runs down.
TINY = {algo: {**TINY_TRAIN[algo], "eval_freq": 1000} for algo in ("clwpo", "masac")}
SOURCES = {"encoder", "actor_input", "critic_input"}


def tiny_run(folder: Path, algo: str, task: str) -> Path:
    hyperparams = dict(TINY[algo])
    if task == "pursuit":
        del hyperparams["image_size"]  # pursuit's 7x7x3 grid is not resized
    return train(algo, task, seed=0, episodes=3, hyperparams=hyperparams, log_folder=folder, progress_bar=False)


@pytest.fixture(scope="module")
def clwpo_pong(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_run(tmp_path_factory.mktemp("logs"), "clwpo", "cooperative_pong")


@pytest.fixture(scope="module")
def masac_pistonball(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_run(tmp_path_factory.mktemp("logs"), "masac", "pistonball_5")


def check_ranges(report: dict[str, Any], discrete: bool = True) -> None:
    assert math.isfinite(report["q_return_corr"]) and abs(report["q_return_corr"]) <= 1.0
    assert math.isfinite(report["mean_q"]) and math.isfinite(report["mean_return"])
    for key in ("actor_input_std", "actor_input_mean_abs", "critic_input_std", "critic_input_mean_abs"):
        assert report[key] >= 0.0
    assert report["actor_input_std"] > 0.0  # the inputs differ between states
    # Discrete actions: the critics' Q of an agent's own actions differ; continuous ones have no gap.
    assert report["action_gap"] > 0.0 if discrete else math.isnan(report["action_gap"])
    # The critics read every agent's actor input side by side.
    assert report["critic_input_dim"] == len(report["agents"]) * report["actor_input_dim"]


# --- the report -------------------------------------------------------------------------------------------


def test_clwpo_report_on_cooperative_pong(clwpo_pong: Path) -> None:
    report = probe(clwpo_pong, episodes=2, steps=60, seed=0, branch_states=4, continuations=2)
    assert (report["algo"], report["model_class"], report["task"]) == ("clwpo", "CLWPO", "cooperative_pong")
    assert report["agents"] == ["paddle_0", "paddle_1"]
    assert report["episodes_played"] >= 2 and report["steps_played"] >= 60 and report["q_return_episodes"] == 2
    assert report["q_return_rows"] % 2 == 0 and report["q_return_rows"] <= 2 * report["steps_played"]
    check_ranges(report)
    assert -1.0 <= report["q_soft_return_corr"] <= 1.0 and report["mean_soft_return"] >= report["mean_return"]
    for key in ("q_return_corr_by_agent", "q_soft_return_corr_by_agent"):
        assert list(report[key]) == report["agents"] and all(-1.0 <= c <= 1.0 for c in report[key].values())
    for key in ("q_return_corr_interval_by_agent", "q_soft_return_corr_interval_by_agent"):
        assert list(report[key]) == report["agents"] and all(-1.0 <= lo <= hi <= 1.0 for lo, hi in report[key].values())
    policy = TINY_CLWPO["policy_kwargs"]
    assert report["encoder_dim"] == policy["embed_dim"]
    assert report["actor_input_dim"] == policy["hidden_dim"] + policy["local_dim"] + policy["embed_dim"]

    assert set(report["r2"]) == {"paddle_0", "paddle_1"}
    for by_source in report["r2"].values():
        assert set(by_source) == SOURCES
        for scores in by_source.values():
            assert set(scores) == set(report["r2_variables"]) == set(probe_state.PONG.variables)
            assert all(value <= 1.0 for value in scores.values() if math.isfinite(value))
        # The paddle moves with the policy's actions: its height is a non-constant target with a finite R^2.
        assert math.isfinite(by_source["encoder"]["own_paddle_y"])
    assert report["r2_train_rows"] + report["r2_test_rows"] == report["steps_played"]

    ceiling = report["return_ceiling"]
    assert (ceiling["states"], ceiling["returns_per_state"]) == (4, 3) and ceiling["trunk_episodes"] >= 1
    assert list(ceiling["by_agent"]) == ["paddle_0", "paddle_1"]
    for stats in ceiling["by_agent"].values():
        assert set(stats) == {"ceiling", "q_corr", "q_mu_corr", "mu_std", "noise_std"}
        assert stats["noise_std"] >= 0.0 and (math.isnan(stats["ceiling"]) or 0.0 <= stats["ceiling"] <= 1.0)
    assert "4. Return ceiling: 3 returns of each of 4 random states" in format_report(report)


def test_per_agent_correlation_ignores_the_offset_between_agents() -> None:
    """Agent 1's Q sits 10 above agent 0's (its larger entropy bonus): pooled, that offset hides the tracking."""
    q = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]])
    g = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    # By hand: deviations q (-6, 4, -5, 5, -4, 6), g (-1, -1, 0, 0, 1, 1): 4 / sqrt(154 * 4).
    assert correlation(q, g) == pytest.approx(4.0 / math.sqrt(154.0 * 4.0), rel=1e-9)
    by_agent = agent_correlations(q, g, ["a", "b"])
    assert list(by_agent) == ["a", "b"] and by_agent == pytest.approx({"a": 1.0, "b": 1.0}, rel=1e-9)
    # A constant column has no correlation.
    assert math.isnan(agent_correlations(q, np.stack([g[:, 0], np.ones(3)], axis=1), ["a", "b"])["b"])


def test_episode_intervals_resample_whole_episodes() -> None:
    # Two copies of one episode: every resample is that episode again, so the interval is its correlation.
    q, g = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 5.0]]), np.array([[0.0, 2.0], [2.0, 1.0], [3.0, 3.0]])
    expected = [correlation(q[:, i], g[:, i]) for i in range(2)]
    np.testing.assert_allclose(episode_intervals([q, q], [g, g], seed=0, draws=50), [[c, c] for c in expected], rtol=1e-9)
    # Episodes that disagree (corr +1 and -1, 0 together): a quarter of the draws repeat each of them, so the 90%
    # interval runs from -1 to 1.
    up = np.arange(3.0)[:, None]
    bounds = episode_intervals([up, up], [up, up[::-1]], seed=0, draws=4_000)
    np.testing.assert_allclose(bounds, [[-1.0, 1.0]], atol=1e-9)
    # A constant return has no correlation in any draw; the other agent keeps its interval.
    assert np.isnan(episode_intervals([up, up], [np.ones((3, 1))] * 2, seed=0, draws=10)).all()
    mixed = episode_intervals([np.hstack([up, up])] * 2, [np.hstack([up, np.ones((3, 1))])] * 2, seed=0, draws=10)
    assert np.isnan(mixed[1]).all()
    np.testing.assert_allclose(mixed[0], [1.0, 1.0], rtol=1e-9)


def test_masac_report_from_the_command_line(masac_pistonball: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out, json_path = tmp_path / "probe.txt", tmp_path / "numbers.json"
    argv = ["probe", str(masac_pistonball), "--episodes", "2", "--steps", "40", "--seed", "1", "--branch-states", "3"]
    assert main([*argv, "--out", str(tmp_path), "--json", str(json_path)]) == 0  # a folder gets probe.txt
    printed = capsys.readouterr().out
    assert str(masac_pistonball) in printed.splitlines()[0] and "model.zip" in printed.splitlines()[0]
    for section in ("1. Q-return correlation", "2. Between-state spread", "3. Ridge R^2", "4. Return ceiling: 3 returns"):
        assert section in printed
    assert all(f"   piston_{i}: corr(Q, G) " in printed for i in range(5))
    assert out.read_text().strip() == printed.strip()

    report = json.loads(json_path.read_text())
    assert (report["model_class"], report["task"]) == ("MASAC", "pistonball_5")
    check_ranges(report)
    assert report["actor_input_dim"] == report["encoder_dim"] == TINY_MASAC["policy_kwargs"]["features_dim"]
    assert list(report["r2"]) == [f"piston_{i}" for i in range(5)]
    for by_source in report["r2"].values():
        # MASAC's actors read the encoder output itself.
        assert by_source["encoder"] == by_source["actor_input"]
        assert math.isfinite(by_source["encoder"]["own_piston_y"]) and by_source["encoder"]["own_piston_y"] <= 1.0
        for scores in by_source.values():
            assert all(value is None or value <= 1.0 for value in scores.values())
    # The critics' input is one joint state: the same read-out of the ball for every agent.
    assert len({by_source["critic_input"]["ball_x"] for by_source in report["r2"].values()}) == 1

    # The same seed plays the same episodes.
    assert main(argv) == 0
    assert capsys.readouterr().out.strip() == printed.strip()


def test_task_without_state_reader_skips_the_read_outs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tiny_run(tmp_path, "masac", "pursuit")
    json_path = tmp_path / "probe.json"
    assert main(["probe", str(run), "--episodes", "2", "--steps", "0", "--branch-states", "0", "--json", str(json_path)]) == 0
    printed = capsys.readouterr().out
    assert "4. Return ceiling: skipped (--branch-states 0)." in printed
    assert "3. Ridge R^2 of the decision variables: skipped, task 'pursuit' has no game-state reader" in printed
    report = json.loads(json_path.read_text())
    assert report["r2"] is None and "pursuit" in report["r2_note"]
    check_ranges(report)


def test_continuous_actions(tmp_path: Path) -> None:
    """Box actions: the critics get the scaled joint action, own slot included (``own_actions``)."""
    hyperparams = {**TINY["masac"], "continuous": True}
    run = train("masac", "pistonball_5", episodes=2, hyperparams=hyperparams, log_folder=tmp_path, progress_bar=False)
    report = probe(run, episodes=2, steps=0, branch_states=3, continuations=1)
    check_ranges(report, discrete=False)
    # Continuous actions replay exactly too (the env's own actions are kept, not the scaled ones).
    assert report["return_ceiling"]["states"] == 3
    # With --steps 0 exactly --episodes episodes are played, and section 1 uses them all.
    assert report["episodes_played"] == 2 and report["q_return_rows"] == 5 * report["steps_played"]
    assert report["r2"] is not None


# --- the networks' inputs ------------------------------------------------------------------------------------


def test_clwpo_inputs_are_what_the_policy_acts_on(clwpo_pong: Path) -> None:
    """The probe's pass over a whole episode rebuilds the GRU state and local mean that ``predict`` carried."""
    _, model = load_run(clwpo_pong)
    assert isinstance(model, CLWPO)
    # In fp32 both passes agree to rounding (CLWPO's default bf16 autocast differs between them by ~1e-3).
    model.policy.mixed_precision = False
    env = tiny_env("cooperative_pong", n_envs=1, seed=3, frame_stack=2, max_cycles=12)
    obs, state, start = np.asarray(env.reset()), None, np.ones(env.num_envs, dtype=bool)
    frames, actions, features, rewards = [], [], [], []
    done = False
    while not done:
        action, state = model.predict(obs, state, start, deterministic=False)
        assert state is not None
        frames.append(obs)
        actions.append(action)
        features.append(np.concatenate([state[0], state[1]], axis=-1))  # (n, H + Z); e^i is checked below
        next_obs, reward, dones, _ = env.step(action)
        obs = np.asarray(next_obs)
        rewards.append(reward)
        start, done = dones, bool(dones[0])
    env.close()
    episode = Episode(np.stack(frames), np.stack(actions), np.stack(rewards).astype(np.float64), None, False)
    inputs = clwpo_inputs(model, episode)
    steps = len(frames)
    assert steps > 2 and inputs.actor_input.shape == (steps, 2, 40) and inputs.encoder.shape == (steps, 2, 16)
    np.testing.assert_allclose(inputs.actor_input[..., :24], np.stack(features), atol=1e-5)
    np.testing.assert_allclose(inputs.actor_input[..., 24:], inputs.encoder)  # [h, s, e]
    np.testing.assert_allclose(inputs.critic_input, inputs.actor_input.reshape(steps, -1))
    assert inputs.q.shape == (steps, 2) and np.isfinite(inputs.q).all()
    # The policy's entropy at each state, between a deterministic and a uniform policy over pong's 3 actions.
    assert inputs.entropy.shape == (steps, 2) and (inputs.entropy >= 0).all() and (inputs.entropy <= np.log(3) + 1e-6).all()
    # The taken action's Q is one of the critic's per-action values.
    assert not np.allclose(inputs.q, inputs.q[:, :1])


def test_play_records_whole_episodes_with_the_state_each_observation_shows(clwpo_pong: Path) -> None:
    config, model = load_run(clwpo_pong)
    env = probe_env(config, seed=5)
    played = play(model, env, episodes=1, steps=40, reader=state_reader("cooperative_pong"))
    env.close()
    assert sum(len(ep.rewards) for ep in played) >= 40  # whole episodes until there are --steps steps
    for ep in played:
        assert ep.state is not None
        assert len(ep.obs) == len(ep.actions) == len(ep.rewards) == len(ep.state) <= 15  # max_cycles
        assert ep.obs.shape[1:] == (2, 2, 36, 36) and set(np.unique(ep.actions)) <= {0, 1, 2}
        # Row 0 is the episode's first observation: the ball starts at the centre of the 480 x 280 screen.
        np.testing.assert_array_equal(ep.state[0, :, :2], [[240.0, 140.0], [240.0, 140.0]])
        assert not (ep.state[1:, 0, :2] == [240.0, 140.0]).all(axis=-1).any()


def test_replaying_an_episode_from_its_seed_rebuilds_it(clwpo_pong: Path) -> None:
    """The return ceiling rebuilds states by replay: the same seed and actions give the same frames and rewards."""
    config, model = load_run(clwpo_pong)
    env = probe_env(config, seed=0)
    env.seed(11)
    episode = play(model, env, episodes=1, steps=0, reader=None)[0]
    t = len(episode.rewards) // 2
    assert episode.env_actions is not None and episode.policy_states is not None and t > 0
    assert len(episode.policy_states) == len(episode.rewards) and episode.policy_states[t] is not None
    rebuild(env, 11, episode, t)
    for action, frames, reward in zip(episode.env_actions[t:-1], episode.obs[t + 1 :], episode.rewards[t:-1], strict=True):
        obs, rewards, _, _ = env.step(action)
        np.testing.assert_array_equal(obs, frames)
        np.testing.assert_array_equal(rewards, reward)
    # Other actions lead elsewhere, and the rebuild says so.
    changed = episode._replace(env_actions=(episode.env_actions + 1) % 3)
    with pytest.raises(RuntimeError, match=r"not deterministic given its seed and actions.*--branch-states 0"):
        rebuild(env, 11, changed, t)
    env.close()


def test_continuations_discount_the_rewards_after_the_same_action(clwpo_pong: Path) -> None:
    """In 15-step pong episodes the ball never leaves the screen: every return from a state is the same number."""
    config, model = load_run(clwpo_pong)
    branches = return_ceiling(model, config, lambda ep: np.zeros(ep.rewards.shape), states=6, continuations=2, seed=4)
    assert branches.returns.shape == (6, 3, 2) and branches.q.shape == (6, 2) and branches.trunk_episodes >= 2
    # Column 0 is the trunk's own G_t; the continuations sample other actions after a_t, yet earn the same rewards
    # (max_reward / max_cycles per step) until the same time limit, discounted from the same step (float32 rewards).
    np.testing.assert_allclose(branches.returns[:, 1:], np.repeat(branches.returns[:, :1], 2, axis=1), rtol=1e-6)
    assert len(np.unique(branches.returns[:, 0, 0])) > 1  # states at different steps before the time limit
    # Each continuation rebuilt its state (t replayed steps, a_t) and stepped to the episode's end.
    assert branches.env_steps == 2 * 6 * 15


def test_masac_inputs(masac_pistonball: Path) -> None:
    _, model = load_run(masac_pistonball)
    env = tiny_env("pistonball_5", n_envs=1, seed=2, frame_stack=2)
    frames = [np.asarray(env.reset())]
    for _ in range(4):
        frames.append(np.asarray(env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))[0]))
    env.close()
    actions = np.tile(np.arange(5) % 3, (5, 1))
    inputs = masac_inputs(model, Episode(np.stack(frames), actions, np.zeros((5, 5)), None, False), chunk=2)
    assert inputs.encoder.shape == (5, 5, 16) and inputs.critic_input.shape == (5, 80)
    np.testing.assert_array_equal(inputs.critic_input[:, 16:32], inputs.encoder[:, 1])  # agent order
    assert inputs.q.shape == (5, 5) and np.isfinite(inputs.q).all()


def test_discounted_returns() -> None:
    rewards = np.array([[1.0, 0.0], [0.0, 0.0], [2.0, -10.0]])
    np.testing.assert_allclose(discounted_returns(rewards, 0.5), [[1.5, -2.5], [1.0, -5.0], [2.0, -10.0]])


def test_soft_returns_add_the_discounted_entropy_bonus_of_each_next_state() -> None:
    rewards, entropy = np.array([[1.0], [2.0], [3.0]]), np.array([[0.5], [1.0], [2.0]])
    # By hand with alpha 0.1, gamma 0.5: G_2 = 3, G_1 = 2 + 0.5 (0.1 * 2.0 + 3) = 3.6, G_0 = 1 + 0.5 (0.1 * 1.0 + 3.6) = 2.85.
    np.testing.assert_allclose(soft_returns(rewards, entropy, np.array([0.1]), 0.5), [[2.85], [3.6], [3.0]])
    # Zero temperature: the rewards' discounted return.
    np.testing.assert_allclose(soft_returns(rewards, entropy, np.array([0.0]), 0.5), discounted_returns(rewards, 0.5))


# --- game state and read-outs ------------------------------------------------------------------------------


@pytest.mark.parametrize("task", ["cooperative_pong", "pistonball_5"])
def test_state_readers(task: str) -> None:
    env = tiny_env(task, n_envs=1, seed=0, max_cycles=6)
    reader = state_reader(task)
    assert reader is not None
    env.reset()
    width = screen_width(env)
    rows = [reader(env)]
    for _ in range(5):
        env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))
        rows.append(reader(env))
    env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))  # the 6th step ends the episode
    after_reset = reader(env)
    env.close()
    state = np.stack(rows)  # (T, n, V)
    assert state.shape == (6, env.n_agents, len(reader.variables))
    ball_x = state[..., reader.variables.index("ball_x")]
    assert ((ball_x > 0) & (ball_x < width)).all()
    assert np.ptp(ball_x[:, 0]) > 0 and np.ptp(state[..., 1]) > 0  # the ball moves
    assert (ball_x == ball_x[:, :1]).all()  # one ball for every agent
    if task == "cooperative_pong":
        assert width == 480  # 960 / render_ratio 2
        np.testing.assert_array_equal(state[..., 3], state[..., 1] - state[..., 2])
        # The state after the last step is the next episode's first: the ball restarts at the centre.
        assert tuple(after_reset[0, :2]) == (width / 2, 140.0)
    else:
        assert width == 2 * 40 + 5 * 40
        centres = 40 + 40 * (np.arange(5) + 0.5)
        np.testing.assert_allclose(state[..., 3], ball_x - centres)
        np.testing.assert_allclose(state[..., 4], np.abs(ball_x - centres))
        piston_y = state[..., 2]
        assert ((piston_y > 40) & (piston_y < 560)).all() and np.ptp(piston_y) > 0  # the pistons move
    assert state_reader("pursuit") is None


def test_game_state_needs_an_in_process_env() -> None:
    # SuperSuit's ProcConcatVec (num_cpus > 1) has no vec_envs: the games live in the worker processes.
    env = SimpleNamespace(venv=SimpleNamespace(), task="pistonball_5")
    with pytest.raises(ValueError, match="num_cpus=0"):
        probe_state.PISTONBALL(env)  # type: ignore[arg-type]


def test_ridge_r2_decodes_linear_targets_in_primal_and_dual_form() -> None:
    rng = np.random.default_rng(0)
    rows = np.arange(200)
    train, test = rows[:140], rows[140:]
    for dims in (10, 400):  # fewer and more dimensions than rows
        x = rng.normal(size=(200, dims))
        linear = x[:, :3] @ np.array([1.0, -2.0, 0.5])
        noise = rng.normal(size=200)
        score_linear, score_noise = ridge_r2(x, [linear, noise], train, test)
        assert score_linear > 0.9 if dims == 10 else score_linear > 0.3
        assert score_noise < 0.1
    # The dual form is the same ridge: it matches a direct solve on a standardised input.
    x = rng.normal(size=(30, 50))
    y = x[:, 0] + 0.1 * rng.normal(size=30)
    fit, val, test = np.arange(16), np.arange(16, 20), np.arange(20, 30)
    score = ridge_r2(x, [y], np.concatenate([fit, val]), test)[0]
    z = (x - x[:20].mean(0)) / x[:20].std(0)
    direct = []
    for k in range(-6, 2):
        w = np.linalg.solve(z[:20].T @ z[:20] + 16 * 10.0**k * np.eye(50), z[:20].T @ (y[:20] - y[:20].mean()))
        prediction = z[test] @ w + y[:20].mean()
        direct.append(1 - ((y[test] - prediction) ** 2).sum() / ((y[test] - y[test].mean()) ** 2).sum())
    assert any(math.isclose(score, value, rel_tol=1e-6, abs_tol=1e-9) for value in direct)
    assert math.isnan(ridge_r2(x, [np.ones(30)], np.arange(20), test)[0])  # a constant target


def test_ridge_r2_ignores_units_that_only_wake_up_in_the_test_rows() -> None:
    # A ReLU unit that barely moves on the training rows and is large on the test rows carries nothing a ridge can
    # learn; standardised by its tiny training std it would dominate every test prediction.
    rng = np.random.default_rng(1)
    rows = np.arange(200)
    train, test = rows[:140], rows[140:]
    x = rng.normal(size=(200, 10))
    y = x[:, :3] @ np.array([1.0, -2.0, 0.5])
    dead = np.where(rows >= 140, 5.0 + rng.random(200), 1e-5 * rng.normal(size=200))[:, None]
    with_dead = np.concatenate([x, dead, np.zeros((200, 1))], axis=1)
    clean = ridge_r2(x, [y], train, test)[0]
    assert clean > 0.9
    assert math.isclose(ridge_r2(with_dead, [y], train, test)[0], clean, rel_tol=1e-6)
    assert math.isnan(ridge_r2(np.zeros((200, 3)), [y], train, test)[0])  # nothing varies


# --- errors ---------------------------------------------------------------------------------------------------


def test_errors_name_the_fix(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    ppo = tmp_path / "logs" / "ppo" / "pistonball_5" / "seed_0"
    ppo.mkdir(parents=True)
    (ppo / "config.yml").write_text(yaml.safe_dump({"algo": "ppo", "task": "pistonball_5", "seed": 0}))
    (ppo / "model.zip").write_bytes(b"")
    with pytest.raises(ValueError, match=r"'ppo' \(stable_baselines3:PPO\) run; probe supports CLWPO and MASAC") as error:
        probe(ppo)
    assert "clwpo, masac" in str(error.value)

    missing = tmp_path / "logs" / "clwpo" / "pistonball_5" / "seed_3"
    with pytest.raises(FileNotFoundError, match=r"no config\.yml or model\.zip") as not_found:
        probe(missing)
    logs = tmp_path / "logs"
    hint = f"python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed 3 --log-folder {logs}"
    assert hint in str(not_found.value)
    # A run that was cut off: its command.txt is the exact command.
    missing.mkdir(parents=True)
    (missing / "config.yml").write_text(yaml.safe_dump({"algo": "clwpo", "task": "pistonball_5", "seed": 3}))
    (missing / "command.txt").write_text("python -m sb3_clwpo.experiments train --algo clwpo --seed 3 --episodes 7\n")
    with pytest.raises(FileNotFoundError, match=r"has no model\.zip: it is not a finished run.*--episodes 7`"):
        probe(missing)
    # A finished run without its model (as the repository's result folders are): train again with --overwrite.
    (missing / "done").write_text("")
    with pytest.raises(FileNotFoundError, match=r"finished run without its model.*--episodes 7 --overwrite`"):
        probe(missing)
    (missing / "done").unlink()

    with pytest.raises(SystemExit) as exit_info:
        main(["probe", str(missing)])
    assert exit_info.value.code == 2 and "error: RUN_FOLDER" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"episodes \(--episodes\) must be >= 1"):
        probe(ppo, episodes=0)
    with pytest.raises(ValueError, match=r"steps \(--steps\) must be >= 0"):
        probe(ppo, steps=-1)
    with pytest.raises(ValueError, match=r"branch_states \(--branch-states\) must be 0 or >= 2.*--branch-states 0 to skip"):
        probe(ppo, branch_states=1)
    with pytest.raises(ValueError, match=r"continuations \(--continuations\) >= 1"):
        probe(ppo, continuations=0)


def test_report_path_puts_reports_into_folders(tmp_path: Path) -> None:
    assert report_path(None, "probe.txt") is None
    assert report_path(tmp_path, "probe.txt") == tmp_path / "probe.txt"  # an existing folder
    assert report_path(f"{tmp_path}/new/", "probe.json") == tmp_path / "new" / "probe.json"  # a folder to create
    assert report_path(tmp_path / "mine.txt", "probe.txt") == tmp_path / "mine.txt"  # a file name is kept
