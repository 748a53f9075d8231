"""Replay buffers that store whole multi-agent trajectories and sample contiguous windows of them."""

import warnings
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples

try:
    # Only used to warn early when the buffer cannot fit in RAM, as SB3's ReplayBuffer does
    import psutil
except ImportError:  # pragma: no cover
    psutil = None  # type: ignore[assignment]


class MultiAgentSequenceReplayBuffer(ReplayBuffer):
    """
    Replay buffer for teams of agents that stores each step once and samples windows of contiguous steps.

    SB3 sees a flat ``VecEnv`` of ``n_envs = n_copies * n_agents`` envs, flat index ``copy * n_agents + agent``
    (the PettingZoo/SuperSuit layout). The buffer regroups the agents of a copy so that one row holds the
    whole team, and stores the rows of each copy as a circular trajectory (see ``MultiAgentSequenceSamples``
    for the row layout). There is no ``next_observations`` array: the next observation of row ``t`` is row
    ``t + 1``, which halves the memory of pixel buffers compared to SB3's ``ReplayBuffer``.

    Copies write 1 row per ``add`` and 2 after a reset (the reset observation plus the transition), so their
    write positions diverge and are kept per copy in ``pos_per_copy`` / ``full_per_copy``. ``BaseBuffer``'s
    scalar ``pos`` is unused; ``full`` is kept as "every copy is full".

    :param buffer_size: Total number of rows over all env copies. Each copy holds
        ``capacity = max(buffer_size // n_copies, seq_len)`` rows; ``self.buffer_size`` is ``capacity * n_copies``
    :param observation_space: Observation space of one agent (a ``Box``; all agents share it)
    :param action_space: Action space of one agent (``Discrete`` or ``Box``; all agents share it)
    :param device: PyTorch device the samples are moved to
    :param n_envs: Number of flat envs, ``n_copies * n_agents``
    :param optimize_memory_usage: Not supported: this buffer already stores every observation once
    :param handle_timeout_termination: Store time-limit ends as ``truncated`` rather than ``terminated``
        (read from ``infos[i]["TimeLimit.truncated"]``), so that critics can bootstrap through them
    :param n_agents: Number of agents per env copy
    :param seq_len: Default number of contiguous rows per sampled window
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    is_first: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    active: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        *,
        n_agents: int,
        seq_len: int = 2,
    ) -> None:
        if not isinstance(observation_space, spaces.Box):
            raise TypeError(
                f"{type(self).__name__} only supports Box observation spaces (images or vectors), got {observation_space}"
            )
        if not isinstance(action_space, (spaces.Discrete, spaces.Box)):
            raise TypeError(
                f"{type(self).__name__} got action space {action_space}: only Discrete and Box action spaces are supported"
            )
        if optimize_memory_usage:
            raise ValueError(
                "optimize_memory_usage=True is not supported (and not needed): "
                f"{type(self).__name__} already stores every step once, without a separate next-observation array"
            )
        if n_agents < 1 or seq_len < 1 or buffer_size < 1:
            raise ValueError(f"n_agents, seq_len and buffer_size must be >= 1, got {n_agents}, {seq_len}, {buffer_size}")
        if n_envs % n_agents != 0:
            raise ValueError(
                f"n_envs={n_envs} is not a multiple of n_agents={n_agents}: the flat env index must be copy * n_agents + agent"
            )
        self.n_agents = n_agents
        self.n_copies = n_envs // n_agents
        self.seq_len = seq_len
        # A copy must be able to hold at least one window, even for tiny debug buffers
        self.capacity = max(buffer_size // self.n_copies, seq_len)
        # A ReplayBuffer for SB3's isinstance checks (load_replay_buffer, replay_buffer_class), but with
        # its own storage: ReplayBuffer.__init__ would allocate flat obs/next_obs arrays we never use.
        BaseBuffer.__init__(self, self.capacity * self.n_copies, observation_space, action_space, device, n_envs=n_envs)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination

        # Discrete actions are stored as one integer per agent, Box actions flattened to act_dim floats
        self._action_shape: tuple[int, ...] = () if isinstance(action_space, spaces.Discrete) else (self.action_dim,)
        action_dtype = np.int64 if isinstance(action_space, spaces.Discrete) else np.float32

        team = (self.capacity, self.n_copies, self.n_agents)
        # np.zeros maps pages lazily, so memory is only committed as rows are written
        self.observations = np.zeros((*team, *self.obs_shape), dtype=observation_space.dtype)
        self.actions = np.zeros((*team, *self._action_shape), dtype=action_dtype)
        self.rewards = np.zeros(team, dtype=np.float32)
        self.is_first = np.zeros(team[:2], dtype=bool)
        self.terminated = np.zeros(team[:2], dtype=bool)
        self.truncated = np.zeros(team[:2], dtype=bool)
        # Agents that left mid-episode (``info["active"] = False``, common/agent_exits.py) are masked out of the losses
        self.active = np.ones(team, dtype=bool)
        self.pos_per_copy = np.zeros(self.n_copies, dtype=np.int64)
        self.full_per_copy = np.zeros(self.n_copies, dtype=bool)
        # Each copy starts an episode before its first transition, and after each end
        self.needs_first_row = np.ones(self.n_copies, dtype=bool)

        self._check_memory()

    def _check_memory(self) -> None:
        """Warn when the fully filled buffer would not fit in the memory available right now."""
        if psutil is None:
            return
        total_bytes = sum(
            arr.nbytes
            for arr in (
                self.observations,
                self.actions,
                self.rewards,
                self.is_first,
                self.terminated,
                self.truncated,
                self.active,
            )
        )
        available_bytes = psutil.virtual_memory().available
        if total_bytes > available_bytes:
            warnings.warn(
                f"{type(self).__name__} needs {total_bytes / 1e9:.2f} GB once full, but only "
                f"{available_bytes / 1e9:.2f} GB of memory is available: the process may be killed when the buffer "
                "fills up. Lower buffer_size or use smaller observations (downscaled or grayscale images)."
            )

    def size(self) -> int:
        """
        :return: Total number of stored rows over all env copies
        """
        return int(np.where(self.full_per_copy, self.capacity, self.pos_per_copy).sum())

    def reset(self) -> None:
        """Forget every stored row (the arrays are not cleared: rows are never read before being rewritten)."""
        super().reset()
        self.pos_per_copy[:] = 0
        self.full_per_copy[:] = False
        self.needs_first_row[:] = True

    def _write_rows(
        self,
        copies: np.ndarray,
        obs: np.ndarray | int,
        action: np.ndarray | int,
        reward: np.ndarray | float,
        is_first: bool,
        terminated: np.ndarray | bool,
        truncated: np.ndarray | bool,
        active: np.ndarray | bool = True,
    ) -> None:
        """
        Write one row at the write position of each copy in ``copies``, then advance those positions.

        :param copies: Indices of the env copies to write to
        :param obs: Team observations, ``(len(copies), n_agents, *obs_shape)``
        :param action: Joint actions that led to ``obs`` (0 for a first row)
        :param reward: Per-agent rewards received on arriving at ``obs`` (0 for a first row)
        :param is_first: Whether ``obs`` is the first observation of an episode
        :param terminated: Whether ``obs`` is the terminal observation of an episode that really ended
        :param truncated: Whether ``obs`` is the last observation of an episode cut by a time limit
        :param active: Per agent, whether it acts from ``obs`` (False once it has left the episode)
        """
        rows = self.pos_per_copy[copies]
        # Every field is written, so a recycled row keeps nothing from the data it overwrites
        self.observations[rows, copies] = obs
        self.actions[rows, copies] = action
        self.rewards[rows, copies] = reward
        self.is_first[rows, copies] = is_first
        self.terminated[rows, copies] = terminated
        self.truncated[rows, copies] = truncated
        self.active[rows, copies] = active
        rows = rows + 1
        self.full_per_copy[copies[rows == self.capacity]] = True
        self.pos_per_copy[copies] = rows % self.capacity
        self.full = bool(self.full_per_copy.all())

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        Store one step of every env copy, from SB3's flat per-env arrays.

        :param obs: Observations the actions were taken from, ``(n_envs, *obs_shape)``
        :param next_obs: Observations reached, ``(n_envs, *obs_shape)``; SB3 has already replaced them by
            the terminal observation for the envs that are done
        :param action: Actions taken, ``(n_envs,)`` or ``(n_envs, 1)`` for Discrete, ``(n_envs, act_dim)`` for Box
        :param reward: Rewards received, ``(n_envs,)``
        :param done: Episode ends, ``(n_envs,)``; all agents of a copy end together, agent 0 is read
        :param infos: One dict per flat env; ``"TimeLimit.truncated"`` of agent 0 tells a time-limit end, and
            ``"active"`` (default True) whether the agent acts from ``next_obs``. Reset observations count every
            agent as active
        """
        team = (self.n_copies, self.n_agents)
        obs = np.asarray(obs).reshape(*team, *self.obs_shape)
        next_obs = np.asarray(next_obs).reshape(*team, *self.obs_shape)
        action = np.asarray(action).reshape(*team, *self._action_shape)
        reward = np.asarray(reward, dtype=np.float32).reshape(team)
        team_done = np.asarray(done, dtype=bool).reshape(team)[:, 0]
        if self.handle_timeout_termination:
            time_limit = np.array(
                [bool(infos[copy * self.n_agents].get("TimeLimit.truncated", False)) for copy in range(self.n_copies)]
            )
            truncated = team_done & time_limit
        else:
            # Without timeout handling a time-limit end is an ordinary termination, as in SB3's ReplayBuffer
            truncated = np.zeros(self.n_copies, dtype=bool)
        terminated = team_done & ~truncated

        starting = np.flatnonzero(self.needs_first_row)
        if starting.size > 0:
            self._write_rows(starting, obs[starting], 0, 0.0, is_first=True, terminated=False, truncated=False)
        active = np.array([bool(info.get("active", True)) for info in infos]).reshape(team)
        self._write_rows(np.arange(self.n_copies), next_obs, action, reward, False, terminated, truncated, active)
        # SB3's VecEnv auto-resets, so next call's ``obs`` of a finished copy is its new episode's first observation
        self.needs_first_row = team_done.copy()

    def _window_starts(self, seq_len: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows stored per copy and the number of windows of ``seq_len`` rows each copy can give."""
        stored = np.where(self.full_per_copy, self.capacity, self.pos_per_copy)
        return stored, np.maximum(stored - seq_len + 1, 0)

    def can_sample(self, seq_len: int | None = None) -> bool:
        """Whether at least one window of ``seq_len`` rows is stored (e.g. after loading a model without its buffer)."""
        return bool(self._window_starts(self.seq_len if seq_len is None else seq_len)[1].sum() > 0)

    def sample(  # type: ignore[override]
        self,
        batch_size: int,
        env: VecNormalize | None = None,
        seq_len: int | None = None,
    ) -> MultiAgentSequenceSamples:
        """
        Sample ``batch_size`` windows of ``seq_len`` contiguous rows, uniformly over all valid windows.

        A window lies within one copy and never crosses that copy's write head, so its rows are consecutive
        in time; it may cross episode boundaries, which ``is_first`` marks.

        :param batch_size: Number of windows ``B``
        :param env: Optional ``VecNormalize`` to normalise observations and rewards with
        :param seq_len: Rows per window ``T``; defaults to the constructor's ``seq_len``
        :return: The windows, on ``self.device``
        """
        seq_len = self.seq_len if seq_len is None else seq_len
        if seq_len < 1 or batch_size < 1:
            raise ValueError(f"batch_size and seq_len must be >= 1, got {batch_size} and {seq_len}")
        stored, n_starts = self._window_starts(seq_len)
        total_starts = int(n_starts.sum())
        if total_starts == 0:
            raise ValueError(
                f"Cannot sample windows of seq_len={seq_len}: the buffer stores {self.size()} rows, at most "
                f"{int(stored.max())} in one env copy (capacity {self.capacity} per copy), and no copy holds "
                f"{seq_len} rows yet. Collect more steps before training (raise learning_starts) or lower seq_len."
            )
        # One integer per valid (copy, start) pair makes the draw uniform over windows, not over copies
        flat = np.random.randint(0, total_starts, size=batch_size)
        ends = np.cumsum(n_starts)
        copies = np.searchsorted(ends, flat, side="right")
        logical_starts = flat - (ends[copies] - n_starts[copies])
        # Logical row 0 is the oldest row: the write position once full, row 0 before
        oldest = np.where(self.full_per_copy, self.pos_per_copy, 0)
        rows = (oldest[copies, None] + logical_starts[:, None] + np.arange(seq_len)) % self.capacity
        return self._get_samples(rows * self.n_copies + copies[:, None], env=env)

    def _get_samples(  # type: ignore[override]
        self,
        batch_inds: np.ndarray,
        env: VecNormalize | None = None,
    ) -> MultiAgentSequenceSamples:
        """
        Gather windows with fancy indexing (no Python loop over the batch).

        :param batch_inds: ``(B, T)`` flat indices ``row * n_copies + copy`` of the rows of each window
        :param env: Optional ``VecNormalize`` to normalise observations and rewards with
        :return: The windows, on ``self.device``
        """
        rows, copies = np.divmod(batch_inds, self.n_copies)
        observations = self._normalize_obs(self.observations[rows, copies], env)
        assert isinstance(observations, np.ndarray)  # Box observations only: never a dict
        # Fancy indexing already copied the data, so the tensors can share it
        return MultiAgentSequenceSamples(
            observations=self.to_torch(observations, copy=False),
            actions=self.to_torch(self.actions[rows, copies], copy=False),
            rewards=self.to_torch(self._normalize_reward(self.rewards[rows, copies], env), copy=False),
            is_first=self.to_torch(self.is_first[rows, copies].astype(np.float32), copy=False),
            terminated=self.to_torch(self.terminated[rows, copies].astype(np.float32), copy=False),
            truncated=self.to_torch(self.truncated[rows, copies].astype(np.float32), copy=False),
            active=self.to_torch(self.active[rows, copies].astype(np.float32), copy=False),
        )
