"""
Team-episode callbacks: a per-episode CSV log and a stop after a number of team episodes.

Both read the team-level ``info["team_episode"]`` that ``MultiAgentVecEnv`` puts in the info of each
finished copy's first agent (also as ``info["episode"]``, unless an outer ``VecMonitor`` replaced it), so
they count team episodes, not agent episodes (SB3's ``StopTrainingOnMaxEpisodes`` counts every agent's
``done``).
"""

import csv
import os
import time
from collections.abc import Iterator
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

EPISODE_LOG_FIELDS = ("episode", "steps", "team_return", "env_steps", "wall_seconds")


def finished_team_episodes(infos: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    """The team ``episode`` records in one step's infos (one per finished env copy)."""
    for info in infos:
        episode = info.get("team_episode")
        if episode is not None:
            yield episode


class TrainingClock:
    """
    Seconds of training, summed over ``learn`` calls: the episode logs' ``wall_seconds`` column.

    Runs between ``start`` and ``stop`` (training start and end); ``elapsed_seconds`` may be set, to continue the
    count of a run resumed from a checkpoint.
    """

    def __init__(self) -> None:
        self._offset = 0.0  # seconds counted before the current start
        self._started_at: float | None = None

    def start(self) -> None:
        if self._started_at is None:
            self._started_at = time.time()

    def stop(self) -> None:
        self._offset, self._started_at = self.elapsed_seconds, None

    @property
    def elapsed_seconds(self) -> float:
        running = 0.0 if self._started_at is None else time.time() - self._started_at
        return self._offset + running

    @elapsed_seconds.setter
    def elapsed_seconds(self, seconds: float) -> None:
        self._offset = float(seconds)
        if self._started_at is not None:
            self._started_at = time.time()


class TeamEpisodeLogger(BaseCallback):
    """
    Append one CSV row per finished team episode: ``episode, steps, team_return, env_steps, wall_seconds``.

    ``steps`` is the episode length in team steps, ``team_return`` the mean over agents of their
    returns, ``env_steps`` the model's ``num_timesteps`` (agent-steps) when it ended, ``wall_seconds``
    the time since training started. The file is flushed after every row, so a run that is cut off
    keeps its log.

    :param path: CSV file to write (its folder is created)
    :param max_episodes: Log at most this many episodes (None: all). Copies that finish on the same step as the
        last wanted episode add episodes beyond it; with ``StopTrainingOnTeamEpisodes(n)`` this keeps the log at n
    :param verbose: Verbosity
    """

    def __init__(self, path: str, max_episodes: int | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if max_episodes is not None and max_episodes < 1:
            raise ValueError(f"max_episodes must be None or >= 1, got {max_episodes}.")
        self.path, self.max_episodes = path, max_episodes
        self.n_episodes = 0
        self._file: Any = None
        self._writer: Any = None
        self.clock = TrainingClock()

    def _on_training_start(self) -> None:
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        new_file = not os.path.exists(self.path) or os.path.getsize(self.path) == 0
        if self._file is None:
            self._file = open(self.path, "a", newline="")  # noqa: SIM115 - kept open for the whole run
            self._writer = csv.writer(self._file)
            if new_file:
                self._writer.writerow(EPISODE_LOG_FIELDS)
        self.clock.start()

    def _on_step(self) -> bool:
        for episode in finished_team_episodes(self.locals["infos"]):
            if self.max_episodes is not None and self.n_episodes >= self.max_episodes:
                break
            self.n_episodes += 1
            wall = self.clock.elapsed_seconds
            self._writer.writerow(
                [self.n_episodes, int(episode["l"]), f"{float(episode['r']):.6g}", self.num_timesteps, f"{wall:.2f}"]
            )
            self._file.flush()
        return True

    def _on_training_end(self) -> None:
        if self._file is not None:
            self._file.flush()
        self.clock.stop()  # a later learn() continues the wall-clock column


class StopTrainingOnTeamEpisodes(BaseCallback):
    """
    Stop training after ``max_episodes`` team episodes (episodes of env copies, not of agents).

    :param max_episodes: Number of team episodes to train for
    :param verbose: Verbosity
    """

    def __init__(self, max_episodes: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if max_episodes < 1:
            raise ValueError(f"max_episodes must be >= 1, got {max_episodes}.")
        self.max_episodes = max_episodes
        self.n_episodes = 0

    def _on_step(self) -> bool:
        self.n_episodes += sum(1 for _ in finished_team_episodes(self.locals["infos"]))
        if self.n_episodes >= self.max_episodes:
            if self.verbose >= 1:
                print(f"Stopping training: {self.n_episodes} team episodes reached (max_episodes={self.max_episodes}).")
            return False
        return True
