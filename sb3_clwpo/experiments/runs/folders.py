"""
The run folder layout, shared by ``train`` (writes it), ``sweep`` (skips finished runs) and ``table`` / ``plot`` (read it).

One run is ``<log-folder>/<algo>/<task>/seed_<seed>/`` with:

- ``config.yml``: the final hyperparameters, with algorithm, task, seed and episodes;
- ``command.txt``: the command that reproduces the run;
- ``episodes.csv``: one row per training team episode (``episode, steps, team_return, env_steps, wall_seconds``, then
  the task's team metrics, e.g. pursuit's ``evaders_caught``: ``common/tasks.py``'s ``TASK_EPISODE_METRICS``);
- ``evaluations.npz``: deterministic team evaluations on a separate env (SB3's ``EvalCallback`` format);
- ``model.zip``: the final model;
- ``tb/``: SB3's logger output (tensorboard events and ``progress.csv``);
- ``done``: written last, so a folder without it is a run that was cut off.
"""

import csv
import json
import re
import sys
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

CONFIG = "config.yml"
COMMAND = "command.txt"
EPISODES = "episodes.csv"
EVALUATIONS = "evaluations.npz"
MODEL = "model.zip"
TENSORBOARD = "tb"
DONE = "done"

_SEED_DIR = re.compile(r"^seed_(\d+)$")


def run_dir(log_folder: str | Path, algo: str, task: str, seed: int) -> Path:
    """The folder of one run."""
    return Path(log_folder) / algo / task / f"seed_{seed}"


def train_command(
    algo: str, task: str, seed: int, episodes: int, log_folder: str | Path, overrides: Mapping[str, Any] | None = None
) -> list[str]:
    """
    The ``train`` command of one run, as an argument list.

    Override values are written as JSON, which ``yaml.safe_load`` reads back to the same value
    (``{"features_dim": 64}``, ``"fixed"``, ``0.0003``), so the command reproduces the run.
    """
    command = [sys.executable, "-m", "sb3_clwpo.experiments", "train", "--algo", algo, "--task", task]
    command += ["--seed", str(seed), "--episodes", str(episodes), "--log-folder", str(log_folder)]
    if overrides:
        command += ["--hyperparams", *(f"{key}:{json.dumps(value)}" for key, value in overrides.items())]
    return command


def is_finished(path: str | Path) -> bool:
    """Whether the run in ``path`` ran to its end (its ``done`` marker exists)."""
    return (Path(path) / DONE).is_file()


class Episodes(NamedTuple):
    """
    The columns of an ``episodes.csv``, one entry per team episode: the standard ones, and in ``extras`` the task's
    team metric columns after them (pursuit: ``evaders_caught``), by name in file order (empty for other tasks).
    """

    episode: np.ndarray
    steps: np.ndarray
    team_return: np.ndarray
    env_steps: np.ndarray
    wall_seconds: np.ndarray
    # A read-only empty default: a shared mutable {} would let one Episodes' change show in every other one.
    extras: Mapping[str, np.ndarray] = MappingProxyType({})


# The columns every episodes.csv has (the common.callbacks.EPISODE_LOG_FIELDS that the loggers write).
EPISODE_COLUMNS: tuple[str, ...] = tuple(name for name in Episodes._fields if name != "extras")


def load_episodes(path: str | Path) -> Episodes:
    """
    Read an ``episodes.csv`` (columns by header name; any beyond the standard ones go to ``Episodes.extras``). A run
    cut off while writing can leave a partial last line; rows without every column are skipped.
    """
    with open(path, newline="") as file:
        reader = csv.reader(file)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path} is empty (no header).")
        missing = [name for name in EPISODE_COLUMNS if name not in header]
        if missing:
            raise ValueError(f"{path} lacks the columns {missing} (header: {header}).")
        rows = [row for row in reader if len(row) == len(header) and all(row)]
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    extras = {name: data[:, index] for index, name in enumerate(header) if name not in EPISODE_COLUMNS}
    standard = {name: data[:, header.index(name)] for name in EPISODE_COLUMNS}
    return Episodes(**standard, extras=MappingProxyType(extras))


@dataclass(frozen=True)
class Run:
    """A run folder found on disk."""

    algo: str
    task: str
    seed: int
    path: Path

    @property
    def finished(self) -> bool:
        return is_finished(self.path)

    def episodes(self) -> Episodes:
        return load_episodes(self.path / EPISODES)


def find_runs(log_folders: Iterable[str | Path]) -> list[Run]:
    """
    Every run folder with an ``episodes.csv`` under the log folders, finished or not, sorted by
    algorithm, task and seed. Runs cut off early are kept: ``table`` and ``plot`` use the episodes they have.
    The same algorithm, task and seed in two log folders is one run (the first folder's), with a warning,
    so that it does not count as two seeds.
    """
    runs: dict[tuple[str, str, int], Run] = {}
    for folder in log_folders:
        for csv_path in sorted(Path(folder).glob(f"*/*/seed_*/{EPISODES}")):
            match = _SEED_DIR.match(csv_path.parent.name)
            if match is None:
                continue
            task_dir = csv_path.parent.parent
            run = Run(task_dir.parent.name, task_dir.name, int(match.group(1)), csv_path.parent)
            key = (run.algo, run.task, run.seed)
            if key in runs:
                warnings.warn(f"{run.path} duplicates {runs[key].path}; using the latter.")
                continue
            runs[key] = run
    return [runs[key] for key in sorted(runs)]
