"""Tests for the env modules (``common/tasks.py``, ``env_checker.py``, ``vec_env.py``, ``env_util.py``).

The task registry, ``make_vec_env`` and the SuperSuit fixes of ``MultiAgentVecEnv``.

Small images and short episodes keep the whole file fast; every random choice is seeded.
"""

import warnings
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium
import numpy as np
import pytest
import supersuit as ss
from gymnasium import spaces
from pettingzoo.butterfly import pistonball_v6
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_clwpo.common.env_checker import check_multi_agent_env
from sb3_clwpo.common.env_util import make_vec_env
from sb3_clwpo.common.vec_env import MultiAgentLayout, MultiAgentVecEnv
from tests.conftest import tiny_env

STAY = 1  # discrete pistonball: 0 = down, 1 = stay, 2 = up (pettingzoo docs; the env applies ``action - 1``)
POSSIBLE_AGENTS = {
    "pistonball_5": [f"piston_{i}" for i in range(5)],
    "cooperative_pong": ["paddle_0", "paddle_1"],
    "pursuit": [f"pursuer_{i}" for i in range(6)],
}


@pytest.fixture
def make() -> Iterator[Callable[..., MultiAgentVecEnv]]:
    """``make_vec_env`` with small images by default; closes every env (and its worker processes) afterwards."""
    built: list[MultiAgentVecEnv] = []

    def _make(task: Any = "pistonball_5", **kwargs: Any) -> MultiAgentVecEnv:
        kwargs.setdefault("image_size", 16)
        env = make_vec_env(task, **kwargs)
        built.append(env)
        return env

    yield _make
    for env in built:
        env.close()


def raw_supersuit(n_envs: int = 1, num_cpus: int = 0, base_class: str = "stable_baselines3", max_cycles: int = 10) -> Any:
    """SuperSuit's own pipeline for pistonball_5 with the same preprocessing as ``make_vec_env``."""
    env = pistonball_v6.parallel_env(n_pistons=5, max_cycles=max_cycles, continuous=False)
    env = ss.dtype_v0(ss.resize_v1(ss.color_reduction_v0(env, "full"), 16, 16), np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), n_envs, num_cpus=num_cpus, base_class=base_class)


def fixed_actions(env: MultiAgentVecEnv, n_steps: int, seed: int = 0) -> np.ndarray:
    """The same action sequence for every env built alike: shape ``(n_steps, num_envs, *action_shape)``."""
    space = env.action_space
    if isinstance(space, spaces.Discrete):
        return np.random.default_rng(seed).integers(0, space.n, size=(n_steps, env.num_envs))
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, size=(n_steps, env.num_envs, *space.shape)).astype(space.dtype)


def rollout(env: MultiAgentVecEnv, actions: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]]:
    return [env.step(action) for action in actions]


def assert_same_trajectory(first: list, second: list) -> None:
    for (obs_a, rew_a, done_a, _), (obs_b, rew_b, done_b, _) in zip(first, second, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(done_a, done_b)


def trajectories_differ(first: list, second: list) -> bool:
    return any(not np.array_equal(a[0], b[0]) or not np.array_equal(a[1], b[1]) for a, b in zip(first, second, strict=True))


class ToyParallelEnv(ParallelEnv):
    """
    A tiny parallel env. Agent ``i`` observes a Box of ``obs_shapes[i]`` and acts in ``Discrete(action_sizes[i])``;
    every agent is truncated after ``episode_len`` steps, and agent 0 alone reports ``terminated`` from step
    ``agent_0_ends_at`` on (it stays in ``agents``, as SuperSuit's ``MarkovVectorEnv`` requires).
    """

    metadata: dict[str, Any] = {"name": "toy_v0"}
    render_mode = None

    def __init__(
        self,
        obs_shapes: tuple[tuple[int, ...], ...] = ((2,), (2,)),
        action_sizes: tuple[int, ...] = (2, 2),
        episode_len: int = 4,
        agent_0_ends_at: int | None = None,
    ) -> None:
        self.possible_agents = [f"agent_{i}" for i in range(len(obs_shapes))]
        self.agents = list(self.possible_agents)
        self._obs_spaces = {
            a: spaces.Box(0.0, 1.0, shape, np.float32) for a, shape in zip(self.possible_agents, obs_shapes, strict=True)
        }
        self._act_spaces = {a: spaces.Discrete(n) for a, n in zip(self.possible_agents, action_sizes, strict=True)}
        self.episode_len = episode_len
        self.agent_0_ends_at = agent_0_ends_at
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: np.full(self._obs_spaces[a].shape, self.t / self.episode_len, np.float32) for a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.agents = list(self.possible_agents)
        self.t = 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        self.t += 1
        first = self.possible_agents[0]
        ended = self.agent_0_ends_at is not None and self.t >= self.agent_0_ends_at
        terms = {a: a == first and ended for a in self.agents}
        truncs = dict.fromkeys(self.agents, self.t >= self.episode_len)
        return self._obs(), dict.fromkeys(self.agents, 1.0), terms, truncs, {a: {} for a in self.agents}


# --- 1. seeding ---------------------------------------------------------------------------------


@pytest.mark.parametrize("how", ["seed_then_reset", "reset_seed", "make_seed"])
def test_same_seed_same_trajectory(make, how: str) -> None:
    def seeded_start(env: MultiAgentVecEnv) -> np.ndarray:
        if how == "seed_then_reset":
            env.seed(3)
            return env.reset()
        if how == "reset_seed":
            return env.reset(seed=3)
        return env.reset()

    kwargs = {"seed": 3} if how == "make_seed" else {}
    env_a, env_b = make(n_envs=2, max_cycles=30, **kwargs), make(n_envs=2, max_cycles=30, **kwargs)
    actions = fixed_actions(env_a, 15)
    np.testing.assert_array_equal(seeded_start(env_a), seeded_start(env_b))
    assert_same_trajectory(rollout(env_a, actions), rollout(env_b, actions))


def test_seed_forms_agree_and_different_seeds_differ(make) -> None:
    by_make = make(seed=3).reset()
    by_reset = make().reset(seed=3)
    np.testing.assert_array_equal(by_make, by_reset)

    env_a, env_b = make(max_cycles=30), make(max_cycles=30)
    start_a, start_b = env_a.reset(seed=3), env_b.reset(seed=4)
    assert not np.array_equal(start_a, start_b)  # the ball and the pistons start at random places
    actions = fixed_actions(env_a, 15)
    assert trajectories_differ(rollout(env_a, actions), rollout(env_b, actions))


def test_seed_is_used_by_the_next_reset_only(make) -> None:
    env = make(seed=3)
    first = env.reset()
    assert not np.array_equal(env.reset(), first)  # no re-seeding: a new random start
    np.testing.assert_array_equal(env.reset(seed=3), first)


def test_supersuit_sb3_wrapper_cannot_seed() -> None:
    """Documents the fix: SuperSuit's ``base_class="stable_baselines3"`` wrapper fails on both seeding forms."""
    venv = raw_supersuit()
    try:
        with pytest.raises(AttributeError, match="seed"):
            venv.seed(3)
        with pytest.raises(AttributeError, match="seed"):
            venv.reset(seed=3)
    finally:
        venv.close()


# --- 2. truncation ------------------------------------------------------------------------------


def test_time_limit_sets_truncated(make) -> None:
    max_cycles = 10
    env = make(n_envs=2, seed=2, max_cycles=max_cycles)  # copies get seeds 2 and 3: no early end under "stay"
    env.reset()
    stay = np.full(env.num_envs, STAY)
    for step in range(1, max_cycles + 1):
        _, _, dones, infos = env.step(stay)
        if step < max_cycles:
            assert not dones.any()
            assert not any("TimeLimit.truncated" in info for info in infos)
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is True for info in infos)
    assert all(info["terminal_observation"].shape == env.observation_space.shape for info in infos)

    # SuperSuit's SB3 wrapper ends the episode at the same step but never says it was a time limit.
    venv = raw_supersuit(max_cycles=max_cycles)
    try:
        venv.venv.reset(seed=2)  # the wrapper cannot seed: seed the gymnasium-level env under it
        for _ in range(max_cycles):
            _, _, raw_dones, raw_infos = venv.step(np.full(venv.num_envs, STAY))
        assert raw_dones.all()
        assert not any("TimeLimit.truncated" in info for info in raw_infos)
    finally:
        venv.close()


def _early_termination(make, max_cycles: int = 30) -> tuple[int, int]:
    """The first seed whose pistonball_5 episode under "stay" terminates before ``max_cycles``: (seed, length)."""
    env = make(max_cycles=max_cycles)
    stay = np.full(env.num_envs, STAY)
    for seed in range(20):
        env.reset(seed=seed)
        for step in range(1, max_cycles):
            if env.step(stay)[2].any():
                return seed, step
    raise AssertionError("no seed in range(20) terminates early")


def test_termination_is_not_truncation(make) -> None:
    seed, length = _early_termination(make)
    env = make(seed=seed, max_cycles=30)
    env.reset()
    stay = np.full(env.num_envs, STAY)
    for _ in range(length):
        _, _, dones, infos = env.step(stay)
    assert dones.all()  # a real termination, before the time limit
    assert all(info["TimeLimit.truncated"] is False for info in infos)

    # Termination on the last allowed step: both flags come from PettingZoo; termination wins.
    env = make(seed=seed, max_cycles=length)
    env.reset()
    for _ in range(length):
        _, _, dones, infos = env.step(stay)
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is False for info in infos)


# --- 3. team-level episode info -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("task", "max_cycles", "seed", "n_steps", "action"),
    [
        ("pistonball_5", 10, 0, 25, None),  # copies end by time limit (or earlier)
        ("cooperative_pong", 40, 0, 45, 0),  # paddles that never move: copy 1 (seed 1) loses the ball at step 30
    ],
)
def test_one_team_episode_info_per_finished_copy(make, task: str, max_cycles: int, seed: int, n_steps: int, action) -> None:
    env = make(task, n_envs=2, seed=seed, max_cycles=max_cycles)
    n_copies, n_agents = env.n_copies, env.n_agents
    env.reset()
    actions = fixed_actions(env, n_steps) if action is None else np.full((n_steps, env.num_envs), action)
    returns = np.zeros((n_copies, n_agents), dtype=np.float64)
    lengths = np.zeros(n_copies, dtype=np.int64)
    finished: list[tuple[int, int]] = []
    for step_actions in actions:
        _, rewards, dones, infos = env.step(step_actions)
        returns += rewards.reshape(n_copies, n_agents)
        lengths += 1
        for copy in range(n_copies):
            first = copy * n_agents
            copy_infos = infos[first : first + n_agents]
            assert not any("episode" in info for info in copy_infos[1:])
            if not dones[first]:
                assert "episode" not in copy_infos[0]
                continue
            episode = copy_infos[0]["episode"]
            assert set(episode) == {"r", "l", "t"}
            assert episode["l"] == lengths[copy]
            assert episode["r"] == pytest.approx(returns[copy].mean(), rel=1e-6, abs=1e-6)
            finished.append((copy, int(lengths[copy])))
            returns[copy], lengths[copy] = 0.0, 0
    assert {copy for copy, _ in finished} == set(range(n_copies))
    if task == "cooperative_pong":
        assert any(length < max_cycles for _, length in finished)  # a terminated episode was counted too
        assert len({length for _, length in finished}) > 1  # copies are counted separately


# --- 4. seeds across worker processes -----------------------------------------------------------


def test_worker_processes_get_distinct_seeds(make) -> None:
    in_process = make(n_envs=3, num_cpus=0, seed=5, max_cycles=30)
    workers = make(n_envs=3, num_cpus=2, seed=5, max_cycles=30)  # worker 0 holds copies 0 and 1, worker 1 copy 2
    start = workers.reset()
    np.testing.assert_array_equal(start, in_process.reset())
    actions = fixed_actions(workers, 5)
    trajectory = rollout(workers, actions)
    assert_same_trajectory(trajectory, rollout(in_process, actions))
    for obs in (start, trajectory[-1][0]):
        copies = obs.reshape(3, workers.n_agents, -1)
        assert all(not np.array_equal(copies[i], copies[j]) for i, j in [(0, 1), (0, 2), (1, 2)])

    # Re-seeding a running multi-process env reproduces the start.
    np.testing.assert_array_equal(workers.reset(seed=5), start)

    # SuperSuit alone seeds worker p with seed + p, so copy 2 (worker 1) repeats copy 1 (worker 0, second copy).
    venv = raw_supersuit(n_envs=3, num_cpus=2, base_class="gymnasium")
    try:
        raw_copies = venv.reset(seed=5)[0].reshape(3, workers.n_agents, -1)
        np.testing.assert_array_equal(raw_copies[1], raw_copies[2])
    finally:
        venv.close()


@pytest.mark.parametrize(("num_cpus", "seed"), [(0, None), (0, 3), (2, None), (2, 3)])
def test_reset_infos_one_dict_per_env(make, num_cpus: int, seed: int | None) -> None:
    env = make(n_envs=2, num_cpus=num_cpus, seed=seed, max_cycles=10)
    env.reset()
    assert len(env.reset_infos) == env.num_envs
    assert all(isinstance(info, dict) for info in env.reset_infos)


# --- 5. team-level done -------------------------------------------------------------------------


def test_done_is_team_level(make) -> None:
    env = make(n_envs=3, seed=0, max_cycles=10)
    env.reset()
    any_done = False
    for step_actions in fixed_actions(env, 25):
        dones = env.step(step_actions)[2].reshape(env.n_copies, env.n_agents)
        assert (dones == dones[:, :1]).all()
        any_done |= bool(dones.any())
    assert any_done


def test_done_waits_for_the_whole_team(make) -> None:
    env = make(lambda: ToyParallelEnv(episode_len=4, agent_0_ends_at=2))
    env.reset()
    dones = [env.step(np.zeros(env.num_envs, dtype=np.int64))[2] for _ in range(4)]
    np.testing.assert_array_equal(np.stack(dones), [[False, False]] * 3 + [[True, True]])
    # Without the fix, agent 0 would be "done" on its own from step 2 on:
    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(ToyParallelEnv(episode_len=4, agent_0_ends_at=2)), 1, base_class="stable_baselines3"
    )
    try:
        venv.reset()
        raw_dones = [venv.step(np.zeros(2, dtype=np.int64))[2] for _ in range(2)]
        np.testing.assert_array_equal(np.stack(raw_dones), [[False, False], [True, False]])
    finally:
        venv.close()


# --- 6. layout ----------------------------------------------------------------------------------


def test_layout(make) -> None:
    env = make(n_envs=2)
    expected_agents = tuple(pistonball_v6.parallel_env(n_pistons=5).possible_agents)
    assert (env.n_agents, env.n_copies, env.num_envs) == (5, 2, 10)
    assert env.agent_ids == expected_agents == tuple(POSSIBLE_AGENTS["pistonball_5"])
    layout = env.layout()
    assert isinstance(layout, MultiAgentLayout)
    assert layout == ("pistonball_5", 5, 2, expected_agents, env.observation_space, env.action_space)
    assert (layout.task, layout.n_agents, layout.n_copies, layout.agent_ids) == ("pistonball_5", 5, 2, expected_agents)
    assert layout.observation_space == env.observation_space
    assert layout.action_space == env.action_space


def test_flat_order_is_copy_major(make) -> None:
    two_copies = make(n_envs=2, seed=7, image_size=36).reset()
    copy_0 = make(seed=7, image_size=36).reset()
    copy_1 = make(seed=8, image_size=36).reset()
    np.testing.assert_array_equal(two_copies[:5], copy_0)
    np.testing.assert_array_equal(two_copies[5:], copy_1)
    # The comparison pins agents, not only copies: agents see different slices, and the two copies differ per agent.
    assert not np.array_equal(copy_0[0], copy_0[4])
    assert all(not np.array_equal(copy_0[a], copy_1[a]) for a in range(5))


@pytest.mark.parametrize(
    ("task", "kwargs", "expected"),
    [
        ("pistonball_5", {}, 125),
        ("pistonball_5", {"max_cycles": 17}, 17),
        ("cooperative_pong", {}, 900),
        ("pursuit", {}, 500),
    ],
)
def test_max_episode_steps(make, task: str, kwargs: dict, expected: int) -> None:
    assert make(task, **kwargs).max_episode_steps == expected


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


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: "pistonball_5", r"string 'pistonball_5'.*make_vec_env\('pistonball_5'\)"),
        (lambda: gymnasium.make("CartPole-v1"), r"single-agent gymnasium env.*make_vec_env"),
        (lambda: DummyVecEnv([lambda: gymnasium.make("CartPole-v1")]), r"DummyVecEnv without the multi-agent layout"),
        (lambda: pistonball_v6.parallel_env(n_pistons=3), r"raw PettingZoo.*make_vec_env"),
        (lambda: 3, r"Expected a MultiAgentVecEnv"),
    ],
    ids=["string", "gymnasium_env", "sb3_vec_env", "parallel_env", "other"],
)
def test_check_multi_agent_env_errors(build: Callable[[], Any], match: str) -> None:
    with pytest.raises(TypeError, match=match):
        check_multi_agent_env(build())


def test_check_multi_agent_env_accepts_its_env(make) -> None:
    env = make()
    assert check_multi_agent_env(env) is env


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


def test_vec_env_contract_reaches_the_per_copy_envs() -> None:
    # SB3's indices semantics (None: all, an int, a list) over flat indices copy * n_agents + agent; the agents of
    # one copy share its PettingZoo env, so set_attr and env_method act once per copy.
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    env = tiny_env(n_envs=2)  # 2 copies x 5 pistons
    assert env.get_attr("max_cycles") == [15] * 10 and env.get_attr("max_cycles", 3) == [15]
    env.set_attr("max_cycles", 7, indices=[5])  # copy 1 only
    assert env.get_attr("max_cycles") == [15] * 5 + [7] * 5
    assert [e.par_env.unwrapped.max_cycles for e in env.venv.vec_envs] == [15, 7]
    calls: list[int] = []
    for copy, vec in enumerate(env.venv.vec_envs):
        vec.par_env.unwrapped.count_call = lambda copy=copy: calls.append(copy) or copy
    assert env.env_method("count_call", indices=[0, 1, 9]) == [0, 0, 1]
    assert calls == [0, 1]  # once per copy, not once per agent
    assert env.env_is_wrapped(OrderEnforcingWrapper, [0, 9]) == [True, True]
    assert env.env_is_wrapped(gymnasium.Wrapper) == [False] * 10
    with pytest.raises(AttributeError, match="no_such_attribute"):
        env.get_attr("no_such_attribute")
