"""SB3's own VecEnv wrappers around a ``make_vec_env`` env, with every algorithm of the package."""

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, VecMonitor, VecNormalize

from sb3_clwpo import CLWPO, MASAC
from sb3_clwpo.common.callbacks import TeamEpisodeLogger
from sb3_clwpo.common.env_checker import check_multi_agent_env, multi_agent_layout
from sb3_clwpo.common.evaluation import TeamEvalCallback, evaluate_team_policy
from tests.conftest import tiny_env

MODELS = [MASAC, CLWPO]
WRAPPERS: dict[str, Callable[[VecEnv], VecEnv]] = {
    "VecNormalize": lambda env: VecNormalize(env, norm_obs=False),
    "VecMonitor": VecMonitor,
    "VecFrameStack": lambda env: VecFrameStack(env, n_stack=2),
    "VecMonitor+VecNormalize": lambda env: VecNormalize(VecMonitor(env), norm_obs=False),
}
# pistonball_5 with 15-step episodes, 2 copies: 150 agent-steps per team episode of both copies.
STEPS = 450


@pytest.mark.parametrize("model_class", MODELS)
@pytest.mark.parametrize("wrapper", list(WRAPPERS))
def test_learn_and_predict_through_sb3_wrappers(model_class: Any, wrapper: str, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    env = WRAPPERS[wrapper](tiny_env())
    model = model_class("CnnPolicy", env, seed=0, **kwargs)
    assert model.env_layout.observation_space == env.observation_space  # e.g. VecFrameStack's channels
    log = tmp_path / "episodes.csv"
    model.learn(STEPS, callback=TeamEpisodeLogger(str(log)))
    # One team record per finished copy, even where VecMonitor adds one per agent: 450 agent-steps are 45 team steps
    # of each of the 2 copies, so at least 3 episodes of at most 15 steps each.
    rows = log.read_text().splitlines()[1:]
    assert len(model.ep_info_buffer) == len(rows) >= 6
    assert [int(row.split(",")[1]) for row in rows] == [int(info["l"]) for info in model.ep_info_buffer]
    assert max(int(info["l"]) for info in model.ep_info_buffer) <= 15
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (env.num_envs,)
    returns, lengths = evaluate_team_policy(model, env, n_eval_episodes=2)
    assert len(returns) == 2 and lengths.min() >= 1 and lengths.max() <= 15


def test_vec_monitor_records_every_agent_and_the_team_record_survives() -> None:
    env = VecMonitor(tiny_env(n_envs=1))
    env.reset()
    env.action_space.seed(0)
    steps = 15  # tiny_env's episode length
    magnitude = np.zeros(env.num_envs)
    for _ in range(steps):
        _, rewards, dones, infos = env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))
        magnitude += np.abs(rewards)
    assert dones.all()
    # VecMonitor: one record per agent (its own return); the team record is the mean over agents.
    per_agent = [info["episode"]["r"] for info in infos]
    assert len(per_agent) == 5
    # VecMonitor sums each agent's rewards in float32 and rounds to 6 decimals; pistonball's rewards of +-10s
    # cancel to a return near 0, so the float32 error scales with the summed magnitudes, not with the return
    # (1.25e-5 off a return of 0.0625 was seen).
    tolerance = 4 * steps * np.finfo(np.float32).eps * magnitude.max() + 5e-7
    assert infos[0]["team_episode"]["r"] == pytest.approx(np.mean(per_agent), rel=0, abs=tolerance)
    assert infos[0]["team_episode"]["l"] == steps


@pytest.mark.parametrize("model_class", MODELS)
def test_vec_normalize_saved_and_loaded_beside_the_model(model_class: Any, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    env = VecNormalize(tiny_env(), norm_obs=False, gamma=0.99)
    model = model_class("CnnPolicy", env, seed=0, **kwargs)
    model.learn(300)
    assert model.get_vec_normalize_env() is env
    assert env.ret_rms.count > 1  # the reward statistics were updated during learn
    model.save(tmp_path / "model")
    env.save(str(tmp_path / "vec_normalize.pkl"))
    # As SB3's docs do it: load the statistics onto a fresh env, freeze them, then load the model with it.
    restored = VecNormalize.load(str(tmp_path / "vec_normalize.pkl"), tiny_env())
    restored.training, restored.norm_reward = False, False
    np.testing.assert_allclose(restored.ret_rms.var, env.ret_rms.var)
    loaded = model_class.load(tmp_path / "model", env=restored)
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.get_vec_normalize_env() is restored
    # The replay buffer stores the raw rewards and normalises them when it samples.
    raw = model.replay_buffer.rewards[: model.replay_buffer.pos_per_copy.min()]
    assert np.abs(raw).max() > 0
    sampled = model.replay_buffer.sample(4, env=env, seq_len=2).rewards.numpy()
    assert np.isfinite(sampled).all()


def test_team_eval_callback_syncs_vec_normalize(tmp_path, tiny_kwargs) -> None:
    env = VecNormalize(tiny_env(), norm_obs=False)
    eval_env = VecNormalize(tiny_env(seed=1), norm_obs=False, training=False)
    # 300 agent-steps are 30 calls of the callback (10 flat envs): evaluations at 10, 20 and 30.
    callback = TeamEvalCallback(eval_env, n_eval_episodes=2, eval_freq=10, log_path=str(tmp_path / "evaluations"))
    MASAC("CnnPolicy", env, seed=0, **tiny_kwargs(MASAC)).learn(300, callback=callback)
    assert len(callback.evaluations_results) == 3
    np.testing.assert_allclose(eval_env.ret_rms.var, env.ret_rms.var)
    with pytest.raises(AssertionError, match="not being wrapped the same way"):
        MASAC("CnnPolicy", VecNormalize(tiny_env(), norm_obs=False), seed=0, **tiny_kwargs(MASAC)).learn(
            100, callback=TeamEvalCallback(tiny_env(seed=1), n_eval_episodes=1, eval_freq=5)
        )


def test_layout_reads_through_wrappers() -> None:
    inner = tiny_env()
    stacked = VecFrameStack(VecMonitor(inner), n_stack=3)
    assert check_multi_agent_env(stacked) is inner
    layout = multi_agent_layout(stacked)
    assert (layout.n_agents, layout.n_copies, layout.agent_ids) == (inner.n_agents, inner.n_copies, inner.agent_ids)
    assert layout.observation_space.shape == (3 * inner.observation_space.shape[0], *inner.observation_space.shape[1:])


def test_vec_normalize_of_pixel_observations_is_refused(tiny_kwargs) -> None:
    with pytest.raises(ValueError, match=r"VecNormalize\(env, norm_obs=False\)"):
        MASAC("CnnPolicy", VecNormalize(tiny_env()), **tiny_kwargs(MASAC))


def test_a_model_refuses_a_wrapped_env_of_another_layout(tmp_path, tiny_kwargs) -> None:
    model = MASAC("CnnPolicy", tiny_env(), seed=0, **tiny_kwargs(MASAC))
    with pytest.raises(ValueError, match="observation_space"):
        model.set_env(VecFrameStack(tiny_env(), n_stack=2))
    model.set_env(VecMonitor(tiny_env()))  # same layout: accepted


def test_vec_monitor_on_worker_processes() -> None:
    # VecMonitor asks env_is_wrapped(Monitor), which needs no answer from the workers: no gymnasium wrapper can wrap
    # a PettingZoo env.
    env = VecMonitor(tiny_env(num_cpus=2))
    try:
        assert env.env_is_wrapped(Monitor) == [False] * env.num_envs
        env.reset()
        env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))
    finally:
        env.close()


@pytest.mark.parametrize("model_class", MODELS)
def test_vec_video_recorder_records_training(model_class: Any, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    from stable_baselines3.common.vec_env import VecVideoRecorder

    # pistonball renders rgb_array frames (its registry entry sets the render mode); record the first 20 steps.
    env = VecVideoRecorder(tiny_env(), str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=20)
    model = model_class("CnnPolicy", env, seed=0, **kwargs)
    model.learn(300)
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0
