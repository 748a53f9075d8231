"""Tests for ``MultiAgentSequenceReplayBuffer``: row layout, per-copy circular storage, sampling, pickling, errors."""

import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.utils import set_random_seed

from sb3_clwpo.common import buffers as buffers_module
from sb3_clwpo.common.buffers import MultiAgentSequenceReplayBuffer

VECTOR_SPACE = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32)


def make_buffer(
    buffer_size: int = 64,
    n_copies: int = 1,
    n_agents: int = 2,
    observation_space: spaces.Space = VECTOR_SPACE,
    action_space: spaces.Space | None = None,
    **kwargs: Any,
) -> MultiAgentSequenceReplayBuffer:
    return MultiAgentSequenceReplayBuffer(
        buffer_size,
        observation_space,
        spaces.Discrete(5) if action_space is None else action_space,
        device="cpu",
        n_envs=n_copies * n_agents,
        n_agents=n_agents,
        **kwargs,
    )


def team(values: list[float], n_agents: int, obs_shape: tuple[int, ...] = (1,)) -> np.ndarray:
    """Flat ``(n_copies * n_agents, *obs_shape)`` array where every agent of copy ``c`` sees ``values[c]``."""
    return np.repeat(np.asarray(values, dtype=np.float32), n_agents)[:, None] * np.ones(obs_shape, dtype=np.float32)


COPY_OFFSET = 1000


class StepCounter:
    """
    Drives a buffer so that the observation of a row is ``COPY_OFFSET * copy + rows written to that copy before it``.

    A sampled window is then valid exactly when its observations are consecutive integers, and its copy is
    ``observation // COPY_OFFSET``.
    """

    def __init__(self, buffer: MultiAgentSequenceReplayBuffer) -> None:
        self.buffer = buffer
        self.rows_written = np.zeros(buffer.n_copies, dtype=np.int64)
        self.needs_first = np.ones(buffer.n_copies, dtype=bool)

    def step(self, copy_done: np.ndarray) -> None:
        n_agents = self.buffer.n_agents
        obs = (self.rows_written + COPY_OFFSET * np.arange(self.buffer.n_copies)).astype(np.float32)
        next_obs = obs + self.needs_first
        done = np.repeat(copy_done, n_agents)
        self.buffer.add(
            team(list(obs), n_agents),
            team(list(next_obs), n_agents),
            np.zeros(self.buffer.n_envs, dtype=np.int64),
            np.zeros(self.buffer.n_envs, dtype=np.float32),
            done,
            [{} for _ in range(self.buffer.n_envs)],
        )
        self.rows_written += 1 + self.needs_first
        self.needs_first = np.asarray(copy_done, dtype=bool).copy()


def test_row_layout_with_termination_and_truncation() -> None:
    buffer = make_buffer(n_agents=2)
    no_info: list[dict[str, Any]] = [{}, {}]
    timeout: list[dict[str, Any]] = [{"TimeLimit.truncated": True}, {"TimeLimit.truncated": True}]
    not_done, done = np.array([False, False]), np.array([True, True])
    # Episode 1: o=10 -> 11 -> 12 (terminated). Episode 2: o=20 -> 21 (time limit). Episode 3 starts at 30.
    steps = [
        (10, 11, [1, 2], [0.5, 0.25], not_done, no_info),
        (11, 12, [3, 4], [1.0, 2.0], done, no_info),
        (20, 21, [0, 1], [3.0, 4.0], done, timeout),
        (30, 31, [2, 2], [5.0, 6.0], not_done, no_info),
    ]
    for obs, next_obs, action, reward, dones, infos in steps:
        buffer.add(team([obs], 2), team([next_obs], 2), np.array(action), np.array(reward), dones, infos)

    # One row per observation: (o_t, a_{t-1}, r_t, flags of o_t); each episode opens with an is_first row
    expected_obs = [10, 11, 12, 20, 21, 30, 31]
    assert buffer.size() == len(expected_obs) and buffer.pos_per_copy.tolist() == [len(expected_obs)]
    rows = slice(0, len(expected_obs))
    np.testing.assert_array_equal(buffer.observations[rows, 0, :, 0], [[v, v] for v in expected_obs])
    np.testing.assert_array_equal(buffer.actions[rows, 0], [[0, 0], [1, 2], [3, 4], [0, 0], [0, 1], [0, 0], [2, 2]])
    np.testing.assert_array_equal(buffer.rewards[rows, 0], [[0, 0], [0.5, 0.25], [1, 2], [0, 0], [3, 4], [0, 0], [5, 6]])
    assert buffer.is_first[rows, 0].tolist() == [True, False, False, True, False, True, False]
    assert buffer.terminated[rows, 0].tolist() == [False, False, True, False, False, False, False]
    assert buffer.truncated[rows, 0].tolist() == [False, False, False, False, True, False, False]


def test_time_limit_is_termination_without_timeout_handling() -> None:
    buffer = make_buffer(n_agents=2, handle_timeout_termination=False)
    timeout = [{"TimeLimit.truncated": True}, {"TimeLimit.truncated": True}]
    buffer.add(team([0], 2), team([1], 2), np.zeros(2), np.zeros(2), np.array([True, True]), timeout)
    assert buffer.terminated[:2, 0].tolist() == [False, True]
    assert not buffer.truncated.any()


def test_team_flags_come_from_agent_zero() -> None:
    buffer = make_buffer(n_copies=3, n_agents=2)
    # Copy 0 times out and copy 1 terminates, as agent 0 says; agent 1's done and info must be ignored.
    # Copy 2 carries a stray time-limit info without being done: that is no episode end.
    done = np.array([True, False, True, True, False, True])
    infos = [{"TimeLimit.truncated": True}, {}, {}, {"TimeLimit.truncated": True}, {"TimeLimit.truncated": True}, {}]
    buffer.add(team([0, 0, 0], 2), team([1, 1, 1], 2), np.zeros(6), np.zeros(6), done, infos)
    assert buffer.truncated[1].tolist() == [True, False, False]
    assert buffer.terminated[1].tolist() == [False, True, False]
    assert buffer.needs_first_row.tolist() == [True, True, False]


def test_copies_have_divergent_positions() -> None:
    buffer = make_buffer(buffer_size=40, n_copies=2, n_agents=3)
    driver = StepCounter(buffer)
    driver.step(np.array([False, False]))
    assert buffer.pos_per_copy.tolist() == [2, 2]
    driver.step(np.array([True, False]))
    assert buffer.pos_per_copy.tolist() == [3, 3]
    driver.step(np.array([False, False]))  # copy 0 starts a new episode: 2 rows
    assert buffer.pos_per_copy.tolist() == [5, 4]
    assert buffer.size() == 9
    # Each copy's rows are its own consecutive step counter
    np.testing.assert_array_equal(buffer.observations[:5, 0, 0, 0], np.arange(5))
    np.testing.assert_array_equal(buffer.observations[:4, 1, 2, 0], COPY_OFFSET + np.arange(4))


def test_capacity_per_copy() -> None:
    assert make_buffer(buffer_size=30, n_copies=3).capacity == 10
    assert make_buffer(buffer_size=4, n_copies=3, seq_len=5).capacity == 5


@pytest.mark.parametrize("seq_len", [1, 3, 6])
def test_wrap_around_windows_never_cross_write_head(seq_len: int) -> None:
    capacity = 6
    buffer = make_buffer(buffer_size=2 * capacity, n_copies=2, n_agents=2)
    driver = StepCounter(buffer)
    for step in range(23):
        # Copy 0 resets every 4 steps, copy 1 never: their heads end up at different places
        driver.step(np.array([step % 4 == 3, False]))
    assert buffer.full_per_copy.all() and buffer.full
    assert buffer.pos_per_copy[0] != buffer.pos_per_copy[1]
    assert buffer.size() == 2 * capacity

    obs = buffer.sample(400, seq_len=seq_len).observations.numpy()[:, :, 0, 0].astype(np.int64)
    np.testing.assert_array_equal(np.diff(obs, axis=1), 1)
    # Every window lies within the last ``capacity`` rows of one copy, and every such window is drawn
    newest = driver.rows_written - 1
    starts_per_copy = [set(range(newest[c] - capacity + 1, newest[c] - seq_len + 2)) for c in range(2)]
    starts_per_copy[1] = {start + COPY_OFFSET for start in starts_per_copy[1]}
    starts = set(obs[:, 0].tolist())
    assert starts == starts_per_copy[0] | starts_per_copy[1]


def test_sampling_is_uniform_over_windows_not_copies() -> None:
    buffer = make_buffer(buffer_size=200, n_copies=2, n_agents=1)
    driver = StepCounter(buffer)
    for _ in range(10):
        driver.step(np.array([False, False]))
    driver.step(np.array([True, False]))
    driver.step(np.array([False, False]))
    assert buffer.pos_per_copy.tolist() == [14, 13]
    set_random_seed(3)
    obs = buffer.sample(20_000, seq_len=11).observations.numpy()[:, 0, 0, 0].astype(np.int64)
    # Valid starts: 4 in copy 0 and 3 in copy 1, so each of the 7 windows has probability 1/7
    starts, counts = np.unique(obs, return_counts=True)
    assert starts.tolist() == [0, 1, 2, 3, COPY_OFFSET, COPY_OFFSET + 1, COPY_OFFSET + 2]
    np.testing.assert_allclose(counts / counts.sum(), 1 / 7, atol=0.015)


@pytest.mark.parametrize(
    ("action_space", "action", "expected_shape", "expected_dtype"),
    [
        (spaces.Discrete(3), np.array([1, 2, 0, 1, 2, 0]), (3,), th.int64),
        (spaces.Discrete(3), np.array([[1], [2], [0], [1], [2], [0]]), (3,), th.int64),
        (spaces.Box(-1, 1, shape=(2,)), np.full((6, 2), 0.5), (3, 2), th.float32),
    ],
)
def test_sample_shapes_and_dtypes(
    action_space: spaces.Space, action: np.ndarray, expected_shape: tuple[int, ...], expected_dtype: th.dtype
) -> None:
    image_space = spaces.Box(0, 255, shape=(1, 4, 4), dtype=np.uint8)
    buffer = make_buffer(n_copies=2, n_agents=3, observation_space=image_space, action_space=action_space, seq_len=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.integers(0, 256, size=(6, 1, 4, 4), dtype=np.uint8)
        buffer.add(obs, obs, action, np.ones(6), np.zeros(6, dtype=bool), [{}] * 6)
    assert buffer.observations.dtype == np.uint8
    samples = buffer.sample(7)
    assert samples.observations.shape == (7, 4, 3, 1, 4, 4)
    assert samples.observations.dtype == th.uint8
    assert samples.actions.shape == (7, 4, *expected_shape) and samples.actions.dtype == expected_dtype
    assert samples.rewards.shape == (7, 4, 3) and samples.rewards.dtype == th.float32
    for flags in (samples.is_first, samples.terminated, samples.truncated):
        assert flags.shape == (7, 4) and flags.dtype == th.float32
    assert all(tensor.device == th.device("cpu") for tensor in samples)
    # The stored action survives the reshape (both copies got the same one); first rows carry zeros
    expected = th.as_tensor(action.reshape(2, *expected_shape)[0], dtype=expected_dtype)
    is_first = samples.is_first.bool()
    assert th.equal(samples.actions[~is_first], expected.expand_as(samples.actions[~is_first]))
    assert not samples.actions[is_first].any()


def test_seeded_sampling_is_reproducible() -> None:
    buffer = make_buffer(buffer_size=50, n_copies=2, n_agents=2)
    driver = StepCounter(buffer)
    for step in range(20):
        driver.step(np.array([step % 5 == 4, step % 7 == 6]))
    set_random_seed(42)
    first = buffer.sample(16, seq_len=3)
    set_random_seed(42)
    second = buffer.sample(16, seq_len=3)
    for a, b in zip(first, second, strict=True):
        assert th.equal(a, b)
    assert not th.equal(first.observations, buffer.sample(16, seq_len=3).observations)


def add_step(buffer: MultiAgentSequenceReplayBuffer, step: int, copy_done: list[bool]) -> None:
    """Add one deterministic step (observation, action and reward all derived from ``step``)."""
    n_envs, n_copies = buffer.n_envs, buffer.n_copies
    values = [float(step + 100 * copy) for copy in range(n_copies)]
    buffer.add(
        team(values, buffer.n_agents),
        team([value + 1 for value in values], buffer.n_agents),
        np.full(n_envs, step % 5),
        np.full(n_envs, 0.1 * step),
        np.repeat(copy_done, buffer.n_agents),
        [{"TimeLimit.truncated": step % 2 == 0} for _ in range(n_envs)],
    )


STORAGE = ("observations", "actions", "rewards", "is_first", "terminated", "truncated")
STATE = ("pos_per_copy", "full_per_copy", "needs_first_row")


def test_pickle_round_trip(tmp_path: Any) -> None:
    buffer = make_buffer(buffer_size=10, n_copies=2, n_agents=2)
    for step in range(8):
        add_step(buffer, step, [step in (2, 4), step == 3])
    add_step(buffer, 8, [True, False])  # save with copy 0 waiting to write the first row of a new episode
    save_to_pkl(tmp_path / "buffer.pkl", buffer)
    loaded = load_from_pkl(tmp_path / "buffer.pkl")
    assert isinstance(loaded, MultiAgentSequenceReplayBuffer)
    for name in STORAGE + STATE:
        np.testing.assert_array_equal(getattr(loaded, name), getattr(buffer, name), err_msg=name)
    assert (loaded.n_copies, loaded.n_agents, loaded.seq_len, loaded.capacity) == (2, 2, 2, 5)
    assert loaded.needs_first_row.tolist() == [True, False]

    # Both continue identically, wrapping around again
    for step in range(9, 16):
        add_step(buffer, step, [step == 12, step == 10])
        add_step(loaded, step, [step == 12, step == 10])
    for name in STORAGE + STATE:
        np.testing.assert_array_equal(getattr(loaded, name), getattr(buffer, name), err_msg=name)
    assert loaded.size() == buffer.size() == 10


def test_reset_forgets_rows() -> None:
    buffer = make_buffer(buffer_size=8, n_copies=1)
    driver = StepCounter(buffer)
    for _ in range(10):
        driver.step(np.array([False]))
    buffer.reset()
    assert buffer.size() == 0 and not buffer.full and not buffer.full_per_copy.any()
    buffer.add(team([7], 2), team([8], 2), np.zeros(2), np.zeros(2), np.zeros(2, dtype=bool), [{}, {}])
    assert buffer.size() == 2 and buffer.is_first[0, 0] and not buffer.is_first[1, 0]


def test_unsupported_action_space() -> None:
    with pytest.raises(TypeError, match=r"MultiDiscrete.*only Discrete and Box"):
        make_buffer(action_space=spaces.MultiDiscrete([2, 3]))


def test_unsupported_observation_space() -> None:
    with pytest.raises(TypeError, match="only supports Box observation"):
        make_buffer(observation_space=spaces.Discrete(4))


def test_n_envs_not_multiple_of_n_agents() -> None:
    with pytest.raises(ValueError, match=r"n_envs=5 is not a multiple of n_agents=2"):
        MultiAgentSequenceReplayBuffer(10, VECTOR_SPACE, spaces.Discrete(2), n_envs=5, n_agents=2)


def test_optimize_memory_usage_is_refused() -> None:
    with pytest.raises(ValueError, match=r"optimize_memory_usage.*already stores every step once"):
        make_buffer(optimize_memory_usage=True)


def test_sample_before_enough_rows() -> None:
    buffer = make_buffer(buffer_size=40, n_copies=2, seq_len=4)
    with pytest.raises(ValueError, match=r"seq_len=4.*stores 0 rows.*learning_starts.*lower seq_len"):
        buffer.sample(2)
    buffer.add(team([0, 0], 2), team([1, 1], 2), np.zeros(4), np.zeros(4), np.zeros(4, dtype=bool), [{}] * 4)
    with pytest.raises(ValueError, match=r"seq_len=4.*stores 4 rows, at most 2 in one env copy"):
        buffer.sample(2)
    assert buffer.sample(2, seq_len=2).observations.shape[1] == 2
    with pytest.raises(ValueError, match=r"seq_len=50.*capacity 20 per copy"):
        buffer.sample(2, seq_len=50)


def test_memory_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    fake_psutil = SimpleNamespace(virtual_memory=lambda: SimpleNamespace(available=250_000_000))
    monkeypatch.setattr(buffers_module, "psutil", fake_psutil)
    # 100k rows of two 3x32x32 uint8 observations: 0.61 GB of observations (np.zeros maps it lazily, nothing is touched)
    image_space = spaces.Box(0, 255, shape=(3, 32, 32), dtype=np.uint8)
    with pytest.warns(
        UserWarning, match=r"needs 0\.62 GB once full, but only 0\.25 GB of memory is available.*Lower buffer_size"
    ):
        make_buffer(buffer_size=100_000, observation_space=image_space)


def test_no_memory_warning_when_it_fits(monkeypatch: pytest.MonkeyPatch) -> None:
    fake_psutil = SimpleNamespace(virtual_memory=lambda: SimpleNamespace(available=10**12))
    monkeypatch.setattr(buffers_module, "psutil", fake_psutil)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_buffer(buffer_size=1000)


def test_as_sb3_replay_buffer_class() -> None:
    # SB3 builds the buffer itself and feeds it through ``_store_transition`` (terminal obs substituted)
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env("CartPole-v1", n_envs=2, seed=0)
    model = DQN(
        "MlpPolicy",
        env,
        buffer_size=400,
        learning_starts=10_000,  # collect only: DQN's train() expects SB3's own sample type
        # SB3 annotates replay_buffer_class as type[ReplayBuffer], but only calls the BaseBuffer API on it here
        replay_buffer_class=MultiAgentSequenceReplayBuffer,  # type: ignore[arg-type]
        replay_buffer_kwargs={"n_agents": 1, "seq_len": 4},
        policy_kwargs={"net_arch": [8]},
        device="cpu",
        seed=0,
    )
    model.learn(total_timesteps=100)
    buffer = model.replay_buffer
    assert isinstance(buffer, MultiAgentSequenceReplayBuffer) and buffer.n_copies == 2
    n_episodes = int(buffer.is_first.sum())
    # One transition row per step of each copy, plus one first row per episode started
    assert buffer.size() == model.num_timesteps + n_episodes and n_episodes > 2
    for copy in range(2):
        rows = buffer.pos_per_copy[copy]
        ends = np.flatnonzero(buffer.terminated[:rows, copy])
        # The row after every terminal observation opens the next episode
        assert buffer.is_first[ends[ends + 1 < rows] + 1, copy].all()
        # CartPole terminates when the pole falls, so a terminal observation is outside the bounds
        terminal_obs = buffer.observations[ends, copy, 0]
        assert ((np.abs(terminal_obs[:, 0]) > 2.4) | (np.abs(terminal_obs[:, 2]) > 0.2095)).all()
    assert buffer.sample(8).observations.shape == (8, 4, 1, 4)


def test_sample_normalises_with_vec_normalize() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(make_vec_env("CartPole-v1", n_envs=2), norm_obs=True, norm_reward=True, clip_obs=100.0)
    assert isinstance(env.obs_rms, RunningMeanStd)
    env.obs_rms.mean[:] = 1.0
    env.obs_rms.var[:] = 4.0
    env.ret_rms.var = np.array(16.0)
    space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)
    buffer = make_buffer(n_agents=2, observation_space=space, seq_len=2)
    buffer.add(np.full((2, 4), 3.0), np.full((2, 4), 5.0), np.zeros(2), np.full(2, 8.0), np.zeros(2, dtype=bool), [{}, {}])
    samples = buffer.sample(1, env=env)
    np.testing.assert_allclose(samples.observations[0, :, 0, 0].numpy(), [1.0, 2.0], rtol=1e-4)
    np.testing.assert_allclose(samples.rewards[0, :, 0].numpy(), [0.0, 2.0], rtol=1e-4)
