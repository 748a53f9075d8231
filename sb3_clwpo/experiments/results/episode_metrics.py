"""
Team metrics beside the steps: the numbers of ``table``'s section for tasks whose runs log extra ``episodes.csv``
columns (pursuit: ``evaders_caught``, from ``common/tasks.py``'s ``TASK_EPISODE_METRICS``).

For each mark ``M``, a run's value of a column is its mean over episodes ``1..M``, as Table 1 does for the steps; a
run with fewer than ``M`` episodes has no value at ``M``. Per task, algorithm and mark: the mean and std over seeds
(population std, ``ddof=0``) of the steps, the team return and each metric column. A metric missing from a run's
file (a run logged before the task reported it) leaves that run out of that metric only. NaN cells (an episode the
env reported no metric for, see ``common/callbacks.py``) are kept in the means, so the gap shows as ``nan``.
"""

from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_clwpo.experiments.results.paper import task_sort_key
from sb3_clwpo.experiments.runs.folders import Episodes, Run

# The standard columns shown beside the metrics, in this order before them.
STANDARD_METRICS = ("steps", "team_return")


class SeedSummary:
    """The mean and population std (``ddof=0``) over seeds of a table cell's ``values`` (None without values)."""

    values: tuple[float, ...]

    @property
    def mean(self) -> float | None:
        return float(np.mean(self.values)) if self.values else None

    @property
    def std(self) -> float | None:
        return float(np.std(self.values, ddof=0)) if self.values else None


@dataclass(frozen=True)
class MetricCell(SeedSummary):
    """One column (``metric``) of one algorithm on one task at one mark: each seed's mean over its first episodes."""

    task: str
    algo: str
    mark: int
    metric: str
    seeds: tuple[int, ...]
    values: tuple[float, ...]


def task_metrics(data: Mapping[Run, Episodes]) -> dict[str, tuple[str, ...]]:
    """The columns of the section for each task whose runs have extra columns: the standard ones, then the extras."""
    extras: dict[str, dict[str, None]] = defaultdict(dict)  # an ordered set: the extras in the order first seen
    for run, episodes in sorted(data.items(), key=lambda item: (item[0].algo, item[0].seed)):
        extras[run.task].update(dict.fromkeys(episodes.extras))
    return {task: STANDARD_METRICS + tuple(names) for task, names in extras.items() if names}


def seed_means_at(columns: Iterable[tuple[int, np.ndarray]], mark: int) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """
    Each run's mean of a column over episodes ``1..mark`` (Table 1's value for the steps), for the runs that have
    that many episodes: their seeds and their means, in the order given.

    :param columns: ``(seed, column)`` of each run
    :param mark: Episode mark
    """
    kept = [(seed, float(np.mean(column[:mark]))) for seed, column in columns if len(column) >= mark]
    return tuple(seed for seed, _ in kept), tuple(value for _, value in kept)


def _column(episodes: Episodes, metric: str) -> np.ndarray | None:
    """A run's column by name (standard or extra); None when its file has no such column."""
    return getattr(episodes, metric) if metric in STANDARD_METRICS else episodes.extras.get(metric)


def episode_metric_cells(
    data: Mapping[Run, Episodes], marks: Sequence[int], algo_key: Callable[[str], Any] = str
) -> list[MetricCell]:
    """
    The section's cells, ordered by mark, task (paper order), algorithm (by ``algo_key``) and column (steps, team
    return, then the task's metrics); only tasks whose runs have extra columns are in it.

    :param data: The episodes of each run
    :param marks: Episode marks
    :param algo_key: Sort key of the algorithms (the table's registry order)
    """
    metrics = task_metrics(data)
    runs_by_key: dict[tuple[str, str], list[tuple[int, Episodes]]] = defaultdict(list)
    for run, episodes in data.items():
        if run.task in metrics:
            runs_by_key[(run.task, run.algo)].append((run.seed, episodes))
    cells = []
    for mark in marks:
        for task, algo in sorted(runs_by_key, key=lambda key: (task_sort_key(key[0]), algo_key(key[1]))):
            runs = sorted(runs_by_key[(task, algo)], key=lambda item: item[0])
            for metric in metrics[task]:
                columns = [(seed, column) for seed, episodes in runs if (column := _column(episodes, metric)) is not None]
                seeds, values = seed_means_at(columns, mark)
                cells.append(MetricCell(task, algo, mark, metric, seeds, values))
    return cells


def metric_label(metric: str) -> str:
    """A column's name for a table header: ``evaders_caught`` -> ``Evaders caught``."""
    return metric.replace("_", " ").capitalize()
