"""
``table``: the paper's Table 1 from run folders, with IQM and time-to-target.

- Table 1: for each mark ``M`` (default 1K and 2K episodes), a run's value is the mean of its
  ``steps`` column over episodes ``1..M`` (the paper's "average episode steps on 1K episodes"); a
  run with fewer than ``M`` episodes has no value at ``M``. Per algorithm and task: mean and std over
  seeds (population std, ``ddof=0``), with the paper's numbers beside them.
- IQM: the interquartile mean over seeds of the same values, with a 95% stratified bootstrap interval
  (``rliable``, see ``sb3_clwpo.experiments.results.iqm``).
- Time-to-target: per run, the first episode ``e >= window`` at which the mean steps of episodes
  ``e-window+1..e`` reach the task's target (``<=`` where fewer steps is better, ``>=`` on cooperative
  pong), and the wall-clock seconds and env steps at that episode.
- Team metrics, only for tasks whose runs log extra ``episodes.csv`` columns (pursuit: evaders caught): per mark,
  the mean ± std over seeds of each run's mean steps, team return and metrics over episodes ``1..M``
  (``sb3_clwpo.experiments.results.episode_metrics``).

Writes ``table.md``, ``table.csv``, ``iqm.csv`` and ``time_to_target.csv``, and ``episode_metrics.csv`` when there
are team metrics; missing values are ``-`` in Markdown and empty in CSV.
"""

import csv
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_clwpo.experiments.results.episode_metrics import (
    MetricCell,
    SeedSummary,
    episode_metric_cells,
    metric_label,
    seed_means_at,
)
from sb3_clwpo.experiments.results.iqm import iqm_interval
from sb3_clwpo.experiments.results.paper import (
    DEFAULT_TARGETS,
    HIGHER_IS_BETTER,
    PAPER_ALGOS,
    PAPER_TABLE1,
    TARGET_WINDOW,
    task_label,
    task_sort_key,
)
from sb3_clwpo.experiments.runs.folders import Episodes, Run, find_runs
from sb3_clwpo.experiments.runs.registry import ALGOS, label

DEFAULT_MARKS = (1000, 2000)
EPISODE_METRICS_CSV = "episode_metrics.csv"


def _algo_key(algo: str) -> tuple[int, int, str]:
    """Registry order, then the paper's other algorithms in its column order, then the rest by name."""
    if algo in ALGOS:
        return (0, list(ALGOS).index(algo), algo)
    return (1, PAPER_ALGOS.index(algo), algo) if algo in PAPER_ALGOS else (2, 0, algo)


@dataclass(frozen=True)
class TargetHit:
    """When a run first reached its target."""

    episode: int
    wall_seconds: float
    env_steps: int


def time_to_target(episodes: Episodes, target: float, higher_is_better: bool, window: int = TARGET_WINDOW) -> TargetHit | None:
    """The first episode whose trailing ``window``-episode mean of steps reaches ``target`` (None: never)."""
    steps = episodes.steps
    if len(steps) < window:
        return None
    sums = np.cumsum(np.concatenate([[0.0], steps]))
    # means[i]: mean steps of rows i .. i + window - 1, i.e. ending at row i + window - 1.
    means = (sums[window:] - sums[:-window]) / window
    reached = means >= target if higher_is_better else means <= target
    if not reached.any():
        return None
    row = int(np.argmax(reached)) + window - 1
    return TargetHit(int(episodes.episode[row]), float(episodes.wall_seconds[row]), int(episodes.env_steps[row]))


@dataclass(frozen=True)
class Cell(SeedSummary):
    """One algorithm on one task at one mark: the per-seed values and the paper's number."""

    task: str
    algo: str
    mark: int
    values: tuple[float, ...]
    seeds: tuple[int, ...]
    paper: tuple[float, float | None] | None


def table1_cells(data: Mapping[Run, Episodes], marks: Sequence[int], with_paper_only: bool = True) -> list[Cell]:
    """
    Table 1 cells, ordered by mark, task (paper order) and algorithm (registry order).

    :param data: The episodes of each run
    :param marks: Episode marks
    :param with_paper_only: Also give cells (without values) for the paper's algorithms that have no
        runs, on the tasks that have runs, where the paper has a number at the mark
    """
    steps_by_key: dict[tuple[str, str], list[tuple[int, np.ndarray]]] = defaultdict(list)
    for run, episodes in data.items():
        steps_by_key[(run.task, run.algo)].append((run.seed, episodes.steps))
    cells = []
    for mark in marks:
        paper_mark = PAPER_TABLE1.get(mark, {})
        for task in sorted({task for task, _ in steps_by_key}, key=task_sort_key):
            algos = {algo for key_task, algo in steps_by_key if key_task == task}
            if with_paper_only:
                algos |= {algo for algo in PAPER_ALGOS if algo in paper_mark.get(task, {})}
            for algo in sorted(algos, key=_algo_key):
                seeds, values = seed_means_at(steps_by_key.get((task, algo), []), mark)
                cells.append(Cell(task, algo, mark, values, seeds, paper_mark.get(task, {}).get(algo)))
    return cells


def _fmt(value: float | None, std: float | None = None) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if std is None else f"{value:.2f} ± {std:.2f}"


def _mark_name(mark: int) -> str:
    return f"{mark // 1000}K" if mark % 1000 == 0 else str(mark)


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.0f} s"


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(header)
        for row in rows:
            # Floats rounded to 6 decimals: exact enough, and readable.
            writer.writerow(["" if value is None else round(value, 6) if isinstance(value, float) else value for value in row])


def _seed_values(seeds: Sequence[int], values: Sequence[float]) -> tuple[str, str]:
    """The ``seeds`` and ``values`` cells of a CSV row: each seed and its value, ``;``-separated."""
    return ";".join(map(str, seeds)), ";".join(f"{value:.6g}" for value in values)


def _markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def _table1_section(cells: Sequence[Cell], marks: Sequence[int], out: Path) -> list[str]:
    md = ["Average episode steps over the first M training episodes: mean ± std over seeds (std with ddof=0).", ""]
    for mark in marks:
        rows = [
            [task_label(c.task), label(c.algo), str(len(c.values)), _fmt(c.mean, c.std), _fmt(*c.paper) if c.paper else "-"]
            for c in cells
            if c.mark == mark
        ]
        md += [f"## Average episode steps over the first {_mark_name(mark)} episodes", ""]
        md += [*_markdown_table(["Task", "Algorithm", "Seeds", "Ours", "Paper"], rows), ""]
    header = ["task", "algo", "mark", "n_seeds", "mean", "std", "paper_mean", "paper_std", "seeds", "values"]
    rows_csv = [
        [
            c.task,
            c.algo,
            c.mark,
            len(c.values),
            c.mean,
            c.std,
            *(c.paper or (None, None)),
            *_seed_values(c.seeds, c.values),
        ]
        for c in cells
    ]
    _write_csv(out / "table.csv", header, rows_csv)
    return md


def _iqm_section(cells: Sequence[Cell], reps: int, out: Path) -> list[str]:
    estimates = [(c, *iqm_interval(c.values, reps)) for c in cells if c.values]
    rows = [
        [task_label(c.task), label(c.algo), _mark_name(c.mark), _fmt(iqm), f"[{low:.2f}, {high:.2f}]"]
        for c, iqm, low, high in estimates
    ]
    header = ["task", "algo", "mark", "n_seeds", "iqm", "ci_low", "ci_high"]
    _write_csv(out / "iqm.csv", header, [[c.task, c.algo, c.mark, len(c.values), *rest] for c, *rest in estimates])
    md = [f"## IQM over seeds, 95% stratified bootstrap interval ({reps} reps)", ""]
    return [*md, *_markdown_table(["Task", "Algorithm", "Mark", "IQM", "95% CI"], rows), ""]


def _target_section(data: Mapping[Run, Episodes], targets: Mapping[str, float], window: int, out: Path) -> list[str]:
    hits = {
        run: time_to_target(episodes, targets[run.task], run.task in HIGHER_IS_BETTER, window)
        for run, episodes in data.items()
        if run.task in targets
    }
    header = ["task", "algo", "seed", "target", "window", "episode", "wall_seconds", "env_steps"]
    rows_csv = [
        [
            run.task,
            run.algo,
            run.seed,
            targets[run.task],
            window,
            *((hit.episode, hit.wall_seconds, hit.env_steps) if hit else (None,) * 3),
        ]
        for run, hit in hits.items()
    ]
    _write_csv(out / "time_to_target.csv", header, rows_csv)
    groups: dict[tuple[str, str], list[TargetHit | None]] = defaultdict(list)
    for run, hit in hits.items():
        # A run still in progress that has not reached the target yet may still reach it: it counts only once it has.
        if hit is not None or run.finished:
            groups[(run.task, run.algo)].append(hit)
    rows = []
    for task, algo in sorted(groups, key=lambda key: (task_sort_key(key[0]), _algo_key(key[1]))):
        reached = [hit for hit in groups[(task, algo)] if hit is not None]
        episodes, walls = [hit.episode for hit in reached], [hit.wall_seconds for hit in reached]
        op = ">=" if task in HIGHER_IS_BETTER else "<="
        rows.append(
            [
                task_label(task),
                label(algo),
                f"{op} {targets[task]:g}",
                f"{len(reached)}/{len(groups[(task, algo)])}",
                f"{np.mean(episodes):.1f} ± {np.std(episodes):.1f}" if reached else "-",
                f"{_duration(float(np.mean(walls)))} ± {_duration(float(np.std(walls)))}" if reached else "-",
            ]
        )
    header = ["Task", "Algorithm", "Target", "Runs reaching it", "Episode (mean ± std)", "Wall-clock (mean ± std)"]
    md = [f"## Time to target: first episode whose last {window} episodes average the target steps", ""]
    return [*md, *_markdown_table(header, rows), ""]


def _episode_metrics_section(cells: Sequence[MetricCell], marks: Sequence[int], out: Path) -> list[str]:
    """The team metrics' Markdown (a table per mark and task) and ``episode_metrics.csv`` (a row per cell)."""
    if not cells:
        # No task with team metrics: no section, and no episode_metrics.csv left from an earlier table in ``out``
        # to pass for this one's.
        (out / EPISODE_METRICS_CSV).unlink(missing_ok=True)
        return []
    header = ["task", "algo", "mark", "metric", "n_seeds", "mean", "std", "seeds", "values"]
    rows_csv = [
        [c.task, c.algo, c.mark, c.metric, len(c.values), c.mean, c.std, *_seed_values(c.seeds, c.values)] for c in cells
    ]
    _write_csv(out / EPISODE_METRICS_CSV, header, rows_csv)
    md = ["Team metrics beside the steps: each run's mean over the first M episodes, mean ± std over seeds (ddof=0).", ""]
    for mark in marks:
        md += [f"## Team metrics over the first {_mark_name(mark)} episodes", ""]
        # One table per task: tasks may log different metrics. dict.fromkeys keeps the cells' order.
        for task in dict.fromkeys(c.task for c in cells if c.mark == mark):
            by_algo: dict[str, list[MetricCell]] = defaultdict(list)
            for c in cells:
                if (c.task, c.mark) == (task, mark):
                    by_algo[c.algo].append(c)
            metrics = [c.metric for c in next(iter(by_algo.values()))]
            rows = []
            for algo, row_cells in by_algo.items():
                n_seeds = len(row_cells[0].values)  # the steps' seeds; a metric with fewer says so
                values = [
                    _fmt(c.mean, c.std) + (f" ({len(c.values)} seeds)" if 0 < len(c.values) != n_seeds else "")
                    for c in row_cells
                ]
                rows.append([task_label(task), label(algo), str(n_seeds), *values])
            md += [*_markdown_table(["Task", "Algorithm", "Seeds", *map(metric_label, metrics)], rows), ""]
    return md


def make_tables(
    log_folders: Sequence[str | Path],
    out: str | Path = "benchmarks/results",
    marks: Sequence[int] = DEFAULT_MARKS,
    targets: Mapping[str, float] | None = None,
    window: int = TARGET_WINDOW,
    reps: int = 2_000,
    algos: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
) -> str:
    """
    Compute the tables from the runs under ``log_folders``, write them into ``out`` and return the Markdown.

    :param log_folders: Roots of run folders
    :param out: Output folder (created)
    :param marks: Episode marks of Table 1
    :param targets: Time-to-target per task (merged over ``paper.DEFAULT_TARGETS``); tasks without one are left out
    :param window: Episodes averaged for time-to-target
    :param reps: Bootstrap replications of the IQM intervals
    :param algos: Only these algorithms (None: all found)
    :param tasks: Only these tasks (None: all found)
    """
    runs = [
        run for run in find_runs(log_folders) if (algos is None or run.algo in algos) and (tasks is None or run.task in tasks)
    ]
    if not runs:
        raise ValueError(f"No run folders with an episodes.csv under {[str(folder) for folder in log_folders]}.")
    if any(mark < 1 for mark in marks) or window < 1:
        raise ValueError(f"Marks and the window must be >= 1, got marks={list(marks)}, window={window}.")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = {run: run.episodes() for run in runs}
    cells = table1_cells(data, marks)
    md = [f"# Results of {len(runs)} runs", ""]
    md += _table1_section(cells, marks, out)
    md += _iqm_section(cells, reps, out)
    md += _target_section(data, {**DEFAULT_TARGETS, **(targets or {})}, window, out)
    md += _episode_metrics_section(episode_metric_cells(data, marks, _algo_key), marks, out)
    text = "\n".join(md)
    (out / "table.md").write_text(text)
    return text
