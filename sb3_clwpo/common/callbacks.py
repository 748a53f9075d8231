"""
Team-episode callbacks: a per-episode CSV log and a stop after a number of team episodes.

Both read the team-level ``info["team_episode"]`` that ``MultiAgentVecEnv`` puts in the info of each
finished copy's first agent (also as ``info["episode"]``, unless an outer ``VecMonitor`` replaced it), so
they count team episodes, not agent episodes (SB3's ``StopTrainingOnMaxEpisodes`` counts every agent's
``done``).

``EpisodeLog`` is the CSV file itself, shared with the parameter-sharing reference's logger: the standard columns,
then the team metrics a task declares (``common/tasks.py``'s ``TASK_EPISODE_METRICS``, e.g. pursuit's
``evaders_caught``), read from the team episode record.
"""

import csv
import os
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

EPISODE_LOG_FIELDS = ("episode", "steps", "team_return", "env_steps", "wall_seconds")


def finished_team_episodes(infos: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    """The team ``episode`` records in one step's infos (one per finished env copy)."""
    for info in infos:
        episode = info.get("team_episode")
        if episode is not None:
            yield episode


class EpisodeLog:
    """
    An ``episodes.csv``: the standard columns (``EPISODE_LOG_FIELDS``), then one per extra team metric.

    The header is written once, when the file is new or empty; otherwise rows are appended to it, as a run resumed
    from a checkpoint does (``checkpoint.truncate_episode_log`` keeps the header and the rows the checkpoint saw).
    Rows follow the file's own header, so that a run resumed under other ``extra_fields`` keeps a readable file: a
    metric the file has no column for is left out (with a warning); a column it has that this log cannot fill is an
    error. Every row is flushed, so a run that is cut off keeps its log.

    :param path: CSV file to write (its folder is created)
    :param extra_fields: Names of the team metrics to write after the standard columns
    """

    def __init__(self, path: str, extra_fields: Sequence[str] = ()) -> None:
        extra = tuple(extra_fields)
        clashes = sorted(set(extra) & set(EPISODE_LOG_FIELDS))
        if clashes or len(set(extra)) != len(extra):
            raise ValueError(f"extra_fields must be distinct and not standard columns {EPISODE_LOG_FIELDS}, got {extra}.")
        self.path = path
        self.fields = EPISODE_LOG_FIELDS + extra
        self._missing_warned: set[str] = set()
        self._file: Any = None
        self._writer: Any = None

    @property
    def extra_fields(self) -> tuple[str, ...]:
        """The team metric columns the rows get (the file's own, once an existing file is open)."""
        return self.fields[len(EPISODE_LOG_FIELDS) :]

    def open(self) -> None:
        """Open the file for appending (if not open yet); write the header if the file is new or empty."""
        if self._file is not None:
            return
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        if os.path.exists(self.path) and os.path.getsize(self.path) > 0:
            with open(self.path, newline="") as file:
                self.fields = self._resumed_fields(next(csv.reader(file), []))
            header = None
        else:
            header = self.fields
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 - kept open while training
        self._writer = csv.writer(self._file)
        if header is not None:
            self._writer.writerow(header)

    def _resumed_fields(self, header: Sequence[str]) -> tuple[str, ...]:
        """The columns of an existing file's ``header``, which the appended rows must follow."""
        header = tuple(header)
        unknown = [name for name in header[len(EPISODE_LOG_FIELDS) :] if name not in self.fields]
        if header[: len(EPISODE_LOG_FIELDS)] != EPISODE_LOG_FIELDS or unknown:
            raise ValueError(
                f"{self.path} has the columns {list(header)}, which this log ({list(self.fields)}) cannot append to; "
                "move the file away to start a new log."
            )
        dropped = [name for name in self.fields if name not in header]
        if dropped:
            warnings.warn(f"{self.path} has no columns for {dropped}: its appended rows leave them out.")
        return header

    def write(
        self,
        episode: int,
        steps: int,
        team_return: float,
        env_steps: int,
        wall_seconds: float,
        metrics: Mapping[str, Any] | None = None,
    ) -> None:
        """Append one episode's row; ``metrics`` holds the extra columns' values (e.g. the team episode record)."""
        assert self._writer is not None, "open() must be called before write()"
        row = [episode, int(steps), f"{float(team_return):.6g}", env_steps, f"{wall_seconds:.2f}"]
        row += [self._metric_cell(metrics or {}, name) for name in self.extra_fields]
        self._writer.writerow(row)
        self._file.flush()

    def _metric_cell(self, metrics: Mapping[str, Any], name: str) -> str:
        # A metric the env did not report is written as NaN, not left empty: load_episodes drops rows with empty cells
        # as lines cut off mid-write, which would silently lose the episode's steps and return (the results) over a
        # secondary column; and it is not an error, which would end a long run over that column. NaN reads back as a
        # number and shows in the table's means (np.mean keeps it), so the gap stays visible; a warning says so.
        value = metrics.get(name)
        if value is None:
            if name not in self._missing_warned:
                self._missing_warned.add(name)
                warnings.warn(f"A finished episode has no team metric {name!r}: {self.path} gets NaN in that column.")
            return "nan"
        return f"{float(value):.6g}"

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = self._writer = None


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
    Append one CSV row per finished team episode: ``episode, steps, team_return, env_steps, wall_seconds``, then the
    ``extra_fields`` team metrics of the episode record (``MultiAgentVecEnv`` puts an env's ``info["team_metrics"]``
    there).

    ``steps`` is the episode length in team steps, ``team_return`` the mean over agents of their
    returns, ``env_steps`` the model's ``num_timesteps`` (agent-steps) when it ended, ``wall_seconds``
    the time since training started. The file is flushed after every row, so a run that is cut off
    keeps its log.

    :param path: CSV file to write (its folder is created)
    :param max_episodes: Log at most this many episodes (None: all). Copies that finish on the same step as the
        last wanted episode add episodes beyond it; with ``StopTrainingOnTeamEpisodes(n)`` this keeps the log at n
    :param verbose: Verbosity
    :param extra_fields: Team metrics to write as extra columns (``TASK_EPISODE_METRICS[task]``); a missing one is NaN
    """

    def __init__(self, path: str, max_episodes: int | None = None, verbose: int = 0, extra_fields: Sequence[str] = ()) -> None:
        super().__init__(verbose)
        if max_episodes is not None and max_episodes < 1:
            raise ValueError(f"max_episodes must be None or >= 1, got {max_episodes}.")
        self.path, self.max_episodes = path, max_episodes
        self.n_episodes = 0
        self.log = EpisodeLog(path, extra_fields)
        self.clock = TrainingClock()

    def _on_training_start(self) -> None:
        self.log.open()  # kept open across learn() calls
        self.clock.start()

    def _on_step(self) -> bool:
        for episode in finished_team_episodes(self.locals["infos"]):
            if self.max_episodes is not None and self.n_episodes >= self.max_episodes:
                break
            self.n_episodes += 1
            self.log.write(
                self.n_episodes, episode["l"], episode["r"], self.num_timesteps, self.clock.elapsed_seconds, episode
            )
        return True

    def _on_training_end(self) -> None:
        self.log.flush()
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
