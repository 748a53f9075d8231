"""Save/load, parameters, replay buffers and env checks, parametrised over the package's algorithms."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_clwpo import CLWPO, MASAC, make_vec_env
from sb3_clwpo.common.buffers import MultiAgentSequenceReplayBuffer
from sb3_clwpo.common.off_policy import validate_seq_len
from tests.conftest import TINY_CLWPO, VectorTeamEnv, tiny_env

MODELS = [MASAC, CLWPO]


@pytest.mark.parametrize("model_class", MODELS)
@pytest.mark.parametrize("continuous", [False, True])
def test_save_load_same_actions_and_state(model_class, continuous, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    env = tiny_env(continuous=continuous)
    model = model_class("CnnPolicy", env, seed=1, **kwargs)
    model.learn(150)
    obs = env.reset()
    actions = model.predict(obs, deterministic=True)[0]
    model.save(tmp_path / "model")
    loaded = model_class.load(tmp_path / "model", env=env)
    np.testing.assert_array_equal(actions, loaded.predict(obs, deterministic=True)[0])
    for key, value in model.policy.state_dict().items():
        th.testing.assert_close(value, loaded.policy.state_dict()[key])
    th.testing.assert_close(model.log_ent_coef, loaded.log_ent_coef)
    for name in ("actor_optimizer", "critic_optimizer"):
        saved, restored = getattr(model.policy, name).state_dict(), getattr(loaded.policy, name).state_dict()
        assert saved["state"].keys() == restored["state"].keys() and len(saved["state"]) > 0
        th.testing.assert_close(saved["state"][0]["exp_avg"], restored["state"][0]["exp_avg"])
    assert loaded.env_layout == model.env_layout
    # Loading without an env still predicts, and the layout comes from the file.
    no_env = model_class.load(tmp_path / "model")
    np.testing.assert_array_equal(actions, no_env.predict(obs, deterministic=True)[0])
    # A loaded model keeps training.
    loaded.learn(50, reset_num_timesteps=False)


@pytest.mark.parametrize("model_class", MODELS)
def test_loaded_optimizers_are_fused_adam(model_class, tmp_path, tiny_kwargs) -> None:
    """A model saved with PyTorch's for-loop Adam (as before the fused default) loads with the fused step."""
    model = model_class("CnnPolicy", tiny_env(), seed=1, **tiny_kwargs(model_class))
    assert model.policy.optimizer_kwargs == {"fused": True}
    assert model.policy.actor_optimizer.param_groups[0]["fused"] is True
    model.learn(120)
    for group in model.policy.actor_optimizer.param_groups + model.policy.critic_optimizer.param_groups:
        group["fused"] = None
    model.save(tmp_path / "model")
    loaded = model_class.load(tmp_path / "model", env=tiny_env())
    for name in ("actor_optimizer", "critic_optimizer"):
        assert all(group["fused"] is True for group in getattr(loaded.policy, name).param_groups)
        th.testing.assert_close(
            getattr(model.policy, name).state_dict()["state"][0]["exp_avg"],
            getattr(loaded.policy, name).state_dict()["state"][0]["exp_avg"],
        )
    loaded.learn(40, reset_num_timesteps=False)  # the fused step runs on the loaded state
    # An implementation chosen by the user is kept.
    kwargs = tiny_kwargs(model_class)
    kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], "optimizer_kwargs": {"foreach": False}}
    chosen = model_class("CnnPolicy", tiny_env(), seed=1, **kwargs)
    chosen.save(tmp_path / "chosen")
    reloaded = model_class.load(tmp_path / "chosen")
    assert reloaded.policy.actor_optimizer.param_groups[0]["foreach"] is False
    assert reloaded.policy.actor_optimizer.param_groups[0]["fused"] is None


@pytest.mark.parametrize("model_class", MODELS)
def test_get_set_parameters_and_set_env(model_class, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    env = tiny_env()
    model = model_class("CnnPolicy", env, seed=1, **kwargs)
    other = model_class("CnnPolicy", env, seed=2, **kwargs)
    obs = env.reset()
    other.set_parameters(model.get_parameters())
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], other.predict(obs, deterministic=True)[0])
    model.set_env(tiny_env(seed=5))  # a fresh env of the same task and layout
    model.learn(60)
    with pytest.raises(ValueError, match="does not match the model"):
        model.set_env(tiny_env("pistonball_6"))
    # Another number of copies: SB3 asserts "5 != 10"; this says copies, and to load instead.
    with pytest.raises(ValueError, match=rf"n_copies=1 \(5 agents each\), the model 2.*{model_class.__name__}\.load"):
        model.set_env(tiny_env(n_envs=1))


@pytest.mark.parametrize("model_class", MODELS)
def test_replay_buffer_save_load_and_resume(model_class, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    env = tiny_env()
    model = model_class("CnnPolicy", env, seed=1, **kwargs)
    model.learn(120)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = model_class.load(tmp_path / "model", env=env)
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert isinstance(loaded.replay_buffer, MultiAgentSequenceReplayBuffer)
    assert loaded.replay_buffer.size() == model.replay_buffer.size()
    np.testing.assert_array_equal(loaded.replay_buffer.observations, model.replay_buffer.observations)
    steps = loaded.num_timesteps
    loaded.learn(60, reset_num_timesteps=False)
    assert loaded.num_timesteps == steps + 60


@pytest.mark.parametrize("model_class", MODELS)
def test_load_errors(model_class, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    env = tiny_env()
    model = model_class("CnnPolicy", env, **kwargs)
    model.save(tmp_path / "model")
    with pytest.raises(FileNotFoundError):
        model_class.load(tmp_path / "missing")
    corrupted = tmp_path / "corrupted.zip"
    corrupted.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="corrupted"):
        model_class.load(corrupted)
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes((tmp_path / "model.zip").read_bytes()[:200])
    with pytest.raises(ValueError, match="corrupted"):
        model_class.load(truncated)
    # A sound save whose networks have other sizes than its policy_kwargs build (e.g. an earlier release's defaults).
    with pytest.raises(ValueError, match="other sizes than the ones this version builds") as resized:
        model_class.load(tmp_path / "model", custom_objects={"policy_kwargs": {**model.policy_kwargs, "net_arch": [24]}})
    # Only the class whose defaults changed names the sizes of its earlier saves.
    assert ('"embed_dim": 256' in str(resized.value)) == (model_class is CLWPO)
    # Same per-agent spaces, another task: pistonball_6 has 6 agents.
    with pytest.raises(ValueError, match="task is 'pistonball_6'"):
        model_class.load(tmp_path / "model", env=tiny_env("pistonball_6"))
    # Cooperative pong with the same image size has the very same spaces and 2 agents.
    with pytest.raises(ValueError, match="does not match the model"):
        model_class.load(tmp_path / "model", env=tiny_env("cooperative_pong", n_envs=1))
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model_class.load(tmp_path / "model", env=tiny_env(image_size=40))


@pytest.mark.parametrize("model_class", MODELS)
def test_bad_envs_and_policies(model_class, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    import gymnasium as gym

    with pytest.raises(TypeError, match="single-agent"):
        model_class("CnnPolicy", gym.make("CartPole-v1"), **kwargs)
    with pytest.raises(TypeError, match="multi-agent layout"):
        model_class("MlpPolicy", DummyVecEnv([lambda: gym.make("CartPole-v1")]), **kwargs)
    with pytest.raises(TypeError, match="make_vec_env"):
        model_class("CnnPolicy", "pistonball_5", **kwargs)
    with pytest.raises(ValueError, match='Use "CnnPolicy"'):
        model_class("MlpPolicy", tiny_env(), **kwargs)
    vector_env = make_vec_env(VectorTeamEnv, n_envs=1)
    with pytest.raises(ValueError, match='Use "MlpPolicy"'):
        model_class("CnnPolicy", vector_env, **kwargs)
    model_class("MlpPolicy", vector_env, **kwargs).learn(60)


@pytest.mark.parametrize("model_class", MODELS)
def test_bad_sizes_budgets_and_policy_names(model_class, tiny_kwargs) -> None:
    env = tiny_env()
    for name, value, message in (
        ("batch_size", "8", r"batch_size must be an int >= 1, got '8'"),
        ("buffer_size", 0, r"buffer_size must be an int >= 1, got 0"),
        ("learning_starts", 2.5, r"learning_starts must be an int >= 0, got 2.5"),
        ("gamma", 1.5, r"gamma must be a float in \[0.0, 1.0\] \(the discount\), got 1.5"),
        ("tau", -0.1, r"tau must be a float in \[0.0, 1.0\]"),
        ("ent_coef", "autox", r"ent_coef must be 'auto', 'auto_<init>' \(e.g. 'auto_0.1'\) or a float, got 'autox'"),
        ("ent_coef", "auto_x", r"got 'auto_x'"),
    ):
        with pytest.raises(ValueError, match=message):
            model_class("CnnPolicy", env, **{**tiny_kwargs(model_class), name: value})
    with pytest.raises(ValueError, match=r"policy must be one of 'CnnPolicy', 'MlpPolicy' or a policy class, got 'CNNPolicy'"):
        model_class("CNNPolicy", env, **tiny_kwargs(model_class))
    model = model_class("CnnPolicy", env, **tiny_kwargs(model_class))
    with pytest.raises(ValueError, match=r"total_timesteps must be a finite number >= 0 \(agent-steps"):
        model.learn(-5)
    assert model.num_timesteps == 0
    model.learn(20.0)  # a float budget, as SB3 takes it (learn(1e5))
    assert model.num_timesteps >= 20


def test_seq_len_longer_than_an_episode() -> None:
    validate_seq_len(16, 15)
    with pytest.raises(ValueError, match="longer than an episode"):
        validate_seq_len(17, 15)
    with pytest.raises(ValueError, match=">= 2"):
        validate_seq_len(1, None)


def test_load_on_episodes_shorter_than_the_default_window(tmp_path) -> None:
    # SB3's load builds the model with the default seq_len (16) before it restores the saved one: the window is
    # checked against the env only then, so a model saved on 10-step episodes loads on them.
    env = tiny_env(max_cycles=10)
    model = CLWPO("CnnPolicy", env, **{**TINY_CLWPO, "seq_len": 6})
    model.save(tmp_path / "short")
    loaded = CLWPO.load(tmp_path / "short", env=env)
    assert loaded.seq_len == 6
    with pytest.raises(ValueError, match="longer than an episode"):
        CLWPO("CnnPolicy", env, **{**TINY_CLWPO, "seq_len": 12})


class _MultiDiscreteTeamEnv(VectorTeamEnv):
    def action_space(self, agent: str) -> spaces.MultiDiscrete:
        return spaces.MultiDiscrete([2, 2])


def test_unsupported_action_space_is_refused_clearly() -> None:
    with pytest.raises(TypeError, match="supports Discrete and Box"):
        make_vec_env(_MultiDiscreteTeamEnv)


@pytest.mark.parametrize("model_class", MODELS)
def test_losses_reach_tensorboard(model_class, tmp_path, tiny_kwargs) -> None:
    kwargs = tiny_kwargs(model_class)
    from stable_baselines3.common.logger import configure
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = model_class("CnnPolicy", tiny_env(), **kwargs)
    model.set_logger(configure(str(tmp_path), ["tensorboard"]))
    model.learn(2 * 5 * 15 * 2, log_interval=1)
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert "train/critic_loss" in events.Tags()["scalars"]
    assert "rollout/ep_len_mean" in events.Tags()["scalars"]
