"""
A sweep's jobs and their results, and the ``Backend`` protocol that runs them.

``Job`` is one run (algorithm x task x seed for a number of team episodes) and knows its run folder and
its ``train`` command; ``JobResult`` is how it ended. They live apart from ``sweep`` (which makes the jobs)
and the backends (which run them) so that each of those imports them without importing the other.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from sb3_clwpo.experiments.runs import folders


@dataclass(frozen=True)
class Job:
    """One run of a sweep."""

    algo: str
    task: str
    seed: int
    episodes: int
    hyperparams: Mapping[str, Any] = field(default_factory=dict)

    def path(self, log_folder: str | Path) -> Path:
        return folders.run_dir(log_folder, self.algo, self.task, self.seed)

    def command(self, log_folder: str | Path) -> list[str]:
        """The ``train`` command of this run (progress bar off: the backend's output is a log)."""
        command = folders.train_command(self.algo, self.task, self.seed, self.episodes, log_folder, self.hyperparams)
        return [*command, "--no-progress-bar"]


@dataclass(frozen=True)
class JobResult:
    """How a job ended: its exit status (0: finished) and seconds it took."""

    job: Job
    returncode: int
    seconds: float


class Backend(Protocol):
    """Runs jobs to their end and reports each one's exit status."""

    def run(self, jobs: Sequence[Job], log_folder: Path) -> list[JobResult]: ...
