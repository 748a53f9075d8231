"""``make_vec_env`` (``common/env_util.py``): observation and action formats, bad settings, user factories."""

from typing import Any

import gymnasium
import numpy as np
import pytest
import supersuit as ss
from gymnasium import spaces
from pettingzoo.butterfly import pistonball_v6
from pettingzoo.utils.env import ParallelEnv

from sb3_clwpo.common.env_util import make_vec_env
from sb3_clwpo.common.vec_env import MultiAgentVecEnv
from tests.env_helpers import POSSIBLE_AGENTS, ToyParallelEnv, fixed_actions

# --- 7. observation and action formats ----------------------------------------------------------


@pytest.mark.parametrize(
    ("task", "kwargs", "shape", "dtype", "n_agents"),
    [
        ("pistonball_5", {"image_size": 64}, (1, 64, 64), np.uint8, 5),
        ("pistonball_5", {"frame_stack": 3}, (3, 16, 16), np.uint8, 5),
        ("pistonball_5", {"grayscale": False}, (3, 16, 16), np.uint8, 5),
        ("cooperative_pong", {}, (1, 16, 16), np.uint8, 2),
        ("pursuit", {}, (3, 7, 7), np.float32, 6),
    ],
)
def test_observation_format(make, task: str, kwargs: dict, shape: tuple, dtype: type, n_agents: int) -> None:
    env = make(task, seed=0, **kwargs)
    assert env.n_agents == n_agents
    assert env.agent_ids == tuple(POSSIBLE_AGENTS[task])
    assert env.observation_space.shape == shape
    assert env.observation_space.dtype == dtype
    obs = env.reset()
    next_obs = env.step(fixed_actions(env, 1)[0])[0]
    for array in (obs, next_obs):
        assert array.shape == (env.num_envs, *shape)
        assert array.dtype == dtype
        assert env.observation_space.contains(array[0])


def test_frame_stack_holds_consecutive_frames(make) -> None:
    single = make(seed=0)
    stacked = make(seed=0, frame_stack=3)
    frames = [single.reset()]
    stacked.reset()
    actions = fixed_actions(single, 3)
    for step_actions in actions:
        frames.append(single.step(step_actions)[0])
        stacked_obs = stacked.step(step_actions)[0]
    # after 3 steps the stack holds frames 1, 2, 3 (oldest first)
    np.testing.assert_array_equal(stacked_obs, np.concatenate(frames[1:], axis=1))


def test_continuous_pistonball(make) -> None:
    env = make(continuous=True, seed=0, max_cycles=10)
    assert isinstance(env.action_space, spaces.Box)
    assert env.action_space.shape == (1,)
    env.reset()
    for step_actions in fixed_actions(env, 12):  # crosses the time limit and the automatic reset
        obs, rewards, dones, _ = env.step(step_actions)
        assert obs.shape == (env.num_envs, 1, 16, 16)
        assert rewards.shape == dones.shape == (env.num_envs,)
        assert rewards.dtype == np.float32


@pytest.mark.parametrize("task", ["cooperative_pong", "pursuit"])
def test_continuous_rejected_for_discrete_tasks(task: str) -> None:
    with pytest.raises(ValueError, match=rf"{task}.*only discrete actions"):
        make_vec_env(task, continuous=True)


# --- 8. errors ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("task", "error", "match"),
    [
        ("pistonbal", ValueError, r"Unknown task 'pistonbal'.*pistonball_5"),
        (lambda: pistonball_v6.env(n_pistons=3), TypeError, r"AEC env.*ParallelEnv.*aec_to_parallel"),
        (lambda **kw: gymnasium.make("CartPole-v1"), TypeError, r"single-agent"),
        (lambda: ToyParallelEnv(obs_shapes=((2,), (3,))), ValueError, r"observation_space.*pad_observations_v0"),
        (lambda: ToyParallelEnv(action_sizes=(2, 3)), ValueError, r"action_space.*pad_action_space_v0"),
        (lambda: ToyParallelEnv(obs_shapes=((2,),), action_sizes=(2,)), ValueError, r"1 agent\(s\).*at least 2"),
        (lambda: object(), TypeError, r"not a PettingZoo ParallelEnv"),
        (42, TypeError, r"registry name or a callable"),
    ],
    ids=[
        "unknown_task",
        "aec_env",
        "gymnasium_env",
        "obs_spaces_differ",
        "action_spaces_differ",
        "one_agent",
        "other",
        "not_callable",
    ],
)
def test_make_vec_env_errors(task: Any, error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        make_vec_env(task, image_size=16)


@pytest.mark.parametrize("n_envs", [0, -1, "4", 2.0, True])
def test_make_vec_env_needs_a_copy(n_envs: Any) -> None:
    # A string, a float or a bool names the argument and the fix instead of a TypeError from a comparison.
    with pytest.raises(ValueError, match=r"n_envs must be an int >= 1, got .*pass e.g. n_envs=1"):
        make_vec_env("pistonball_5", n_envs=n_envs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, r"seed must be None or an int >= 0"),
        ({"seed": "0"}, r"seed must be None or an int >= 0"),
        ({"frame_stack": 0}, r"frame_stack must be an int >= 1"),
        ({"image_size": "64"}, r"image_size must be an int >= 1"),
        ({"num_cpus": -2}, r"num_cpus must be an int >= 0"),
    ],
)
def test_make_vec_env_bad_settings(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make_vec_env("pistonball_5", **kwargs)


# --- 9. user factories --------------------------------------------------------------------------


def test_user_factory(make) -> None:
    env = make(lambda: pistonball_v6.parallel_env(n_pistons=3, max_cycles=20), image_size=36, seed=0)
    assert (env.n_agents, env.n_copies, env.num_envs) == (3, 1, 3)
    assert env.agent_ids == ("piston_0", "piston_1", "piston_2")
    assert env.max_episode_steps == 20
    assert env.task == "<lambda>"
    assert env.observation_space.shape == (1, 36, 36)
    assert env.reset().shape == (3, 1, 36, 36)


def test_user_factory_gets_continuous_only_when_asked(make) -> None:
    def factory(**kwargs: Any) -> ParallelEnv:
        received.append(kwargs)
        return pistonball_v6.parallel_env(n_pistons=3, max_cycles=20, **kwargs)

    received: list[dict] = []
    make(factory)
    make(factory, continuous=True)
    assert received == [{}, {"continuous": True}]


def _pixels_changed_per_step(env: MultiAgentVecEnv, steps: int = 5) -> list[int]:
    try:
        previous = env.reset()
        changed = []
        for _ in range(steps):
            obs, _, _, _ = env.step(np.array([env.action_space.sample() for _ in range(env.num_envs)]))
            changed.append(int((obs != previous).sum()))
            previous = obs
        return changed
    finally:
        env.close()


@pytest.mark.parametrize("task", ["pistonball_5", "cooperative_pong"])
def test_pixel_observations_follow_the_game(task: str) -> None:
    """PettingZoo 1.27's butterfly envs redraw only with a render mode; without it every frame is the reset frame."""
    assert min(_pixels_changed_per_step(make_vec_env(task, n_envs=1, seed=0, image_size=36))) > 0
    # The bug this guards against: PettingZoo's default render_mode=None freezes the observations.
    frozen = _pixels_changed_per_step(make_vec_env(task, n_envs=1, seed=0, image_size=36, render_mode=None))
    assert frozen[1:] == [0] * (len(frozen) - 1)


@pytest.mark.parametrize("task", ["pistonball_5", "cooperative_pong"])
def test_image_wrappers_observe_each_agent_once_per_step(task: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The pipeline's frames equal SuperSuit's own chain, with each wrapper's work done once per agent and step."""
    from supersuit.lambda_wrappers.observation_lambda import aec_observation_lambda

    from sb3_clwpo.common.agent_exits import KeepDepartedAgents
    from sb3_clwpo.common.env_util import _preprocess
    from sb3_clwpo.common.tasks import TASKS

    calls = [0]
    modify = aec_observation_lambda._modify_observation

    def counted(self: Any, agent: str, observation: Any) -> Any:
        calls[0] += 1
        return modify(self, agent, observation)

    monkeypatch.setattr(aec_observation_lambda, "_modify_observation", counted)

    def supersuit_chain(env: ParallelEnv) -> ParallelEnv:  # what _preprocess wraps, as SuperSuit alone runs it
        env = ss.dtype_v0(ss.resize_v1(ss.color_reduction_v0(env, "full"), 32, 32), np.uint8)
        return ss.frame_stack_v1(env, 2)

    def play(env: ParallelEnv) -> tuple[list[Any], int]:
        calls[0] = 0
        rng = np.random.default_rng(0)
        record: list[Any] = [env.reset(seed=3)[0]]
        for _ in range(25):  # across the end of the 20-cycle episode
            record.append(env.step({agent: int(rng.integers(3)) for agent in env.agents})[:2])
            if not env.agents:
                record.append(env.reset()[0])
        return record, calls[0]

    ours, our_calls = play(_preprocess(KeepDepartedAgents(TASKS[task](max_cycles=20)), 32, True, 2))
    theirs, their_calls = play(supersuit_chain(KeepDepartedAgents(TASKS[task](max_cycles=20))))
    assert len(ours) == len(theirs) == 27
    for mine, plain in zip(ours, theirs, strict=True):
        parts = [mine] if isinstance(mine, dict) else list(mine)
        plain_parts = [plain] if isinstance(plain, dict) else list(plain)
        for part, plain_part in zip(parts, plain_parts, strict=True):  # observations (and rewards after a step)
            assert part.keys() == plain_part.keys()
            assert all(np.array_equal(part[agent], plain_part[agent]) for agent in part)
    n_agents, n_wrappers, frames = len(ours[0]), 3, 27  # 25 steps and 2 resets
    assert our_calls == n_wrappers * n_agents * frames
    assert their_calls == our_calls + n_wrappers * n_agents * 25  # the frame dropped before each agent's step
