"""
``plot``: Fig. 2 (average team return vs training episodes, and vs wall-clock seconds) and Fig. 5-style ablation
panels, as PNG.

Each run's ``team_return`` is smoothed with a trailing mean over ``smooth`` episodes (fewer at the
start); at each episode, the curve is the mean over the seeds that have that episode, and the band
the standard error (sample std with ``ddof=1`` over sqrt(seeds); none with a single seed). One panel
per task. Runs cut off early (or still running) count where they have episodes; the legend says up to which
episode each curve has all its seeds.

- ``fig2_returns.png``: the algorithms that are not ablations;
- ``fig2_returns_wallclock.png``: the same curves against the seconds of training (each run's ``wall_seconds``), on a
  log axis (the algorithms' runs take from minutes to hours); the mean and band over seeds run up to the end of the
  shortest seed, and each seed's own line is drawn thin beside them (``wallclock_curve``);
- ``fig5_ablations.png``: the paper's Fig. 5 layout: on each task with ablation runs (one row per task),
  one panel per ablation group of the registry (``ABLATION_GROUPS``: (a) sequence length, (b) rollout
  length, (c) policy learning, (d) representation), each with the ablated algorithm beside the group's
  arms. Without ablation runs it is not written.
"""

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.figure import Figure

from sb3_clwpo.experiments.results.paper import task_label, task_sort_key
from sb3_clwpo.experiments.runs.folders import find_runs
from sb3_clwpo.experiments.runs.registry import ABLATION_GROUPS, ALGOS, algo_sort_key, label

DEFAULT_SMOOTH = 50
WALLCLOCK_POINTS = 300  # points of the wall-clock curves' common time grid


class Curve(NamedTuple):
    """
    Mean and standard error over seeds at each point of the x axis, how many seeds each point averages, and, for a
    wall-clock curve, each seed's own line ``(x, y)``.
    """

    x: np.ndarray  # training episodes (1-based), or seconds of training for a wall-clock curve
    mean: np.ndarray
    sem: np.ndarray
    n_seeds: np.ndarray
    seeds: tuple[tuple[np.ndarray, np.ndarray], ...] = ()


class SmoothedRun(NamedTuple):
    """One run's smoothed team returns, one per episode, and the seconds of training at each episode's end."""

    wall_seconds: np.ndarray
    team_return: np.ndarray


def trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each index (of all values so far, before ``window``)."""
    sums = np.cumsum(np.concatenate([[0.0], np.asarray(values, dtype=np.float64)]))
    index = np.arange(1, len(values) + 1)
    start = np.maximum(index - window, 0)
    return (sums[index] - sums[start]) / (index - start)


def aggregate(per_seed: Sequence[np.ndarray]) -> Curve:
    """Mean and standard error over seeds, episode by episode, over the seeds that reached each episode."""
    length = max(len(values) for values in per_seed)
    matrix = np.full((len(per_seed), length), np.nan)
    for row, values in enumerate(per_seed):
        matrix[row, : len(values)] = values
    n_seeds = np.sum(~np.isnan(matrix), axis=0)
    mean = np.nanmean(matrix, axis=0)
    sem = np.zeros(length)
    several = n_seeds > 1
    sem[several] = np.nanstd(matrix[:, several], axis=0, ddof=1) / np.sqrt(n_seeds[several])
    return Curve(np.arange(1, length + 1), mean, sem, n_seeds)


def seed_label(name: str, n_seeds: np.ndarray) -> str:
    """
    Legend entry of a curve: its name and how many seeds it averages.

    A run still going (or cut off) has fewer episodes than the others, so the curve's later part averages
    fewer seeds; the legend says where, rather than counting the short run as a full seed.
    """
    most, last = int(n_seeds.max()), int(n_seeds[-1])
    plural = "s" * (most > 1)
    if most == last:
        return f"{name} ({most} seed{plural})"
    until = int(np.flatnonzero(n_seeds == most)[-1]) + 1
    return f"{name} ({most} seed{plural} to episode {until}, {last} to {len(n_seeds)})"


def wallclock_curve(runs: Sequence[SmoothedRun], points: int = WALLCLOCK_POINTS) -> Curve:
    """
    Mean and standard error over seeds of the smoothed team return against seconds of training.

    Seeds end at different times (a seed whose policy plays longer episodes takes longer per episode), so the mean
    is taken on a common time grid from the latest first episode's end to the earliest last episode's end, where
    every seed has returns: a mean over the seeds still running would let the slowest seed alone draw the curve's
    end. Each seed is interpolated linearly between its episode ends. Its whole line is kept in ``Curve.seeds``, so
    the figure also shows how the longer seeds go on. The grid is geometric: even steps on the log axis it is drawn on.
    """
    start = max(run.wall_seconds[0] for run in runs)
    end = min(run.wall_seconds[-1] for run in runs)
    grid = np.geomspace(max(start, 1e-3), end, points) if end > start else np.array([end])
    curve = aggregate([np.interp(grid, run.wall_seconds, run.team_return) for run in runs])
    return curve._replace(x=grid, seeds=tuple((run.wall_seconds, run.team_return) for run in runs))


def smoothed_runs(log_folders: Sequence[str | Path], smooth: int = DEFAULT_SMOOTH) -> dict[tuple[str, str], list[SmoothedRun]]:
    """``{(task, algo): [SmoothedRun of each seed]}`` of every run under ``log_folders`` with at least one episode."""
    by_key: dict[tuple[str, str], list[SmoothedRun]] = defaultdict(list)
    for run in find_runs(log_folders):
        episodes = run.episodes()
        if len(episodes.team_return):
            smoothed = SmoothedRun(episodes.wall_seconds, trailing_mean(episodes.team_return, smooth))
            by_key[(run.task, run.algo)].append(smoothed)
    return by_key


def load_curves(
    log_folders: Sequence[str | Path], smooth: int = DEFAULT_SMOOTH, wallclock: bool = False
) -> dict[str, dict[str, Curve]]:
    """
    ``{task: {algo: Curve}}`` of the smoothed team returns of every run under ``log_folders``: against training
    episodes (``aggregate``), or with ``wallclock`` against seconds of training (``wallclock_curve``).
    """
    curves: dict[str, dict[str, Curve]] = defaultdict(dict)
    for (task, algo), runs in smoothed_runs(log_folders, smooth).items():
        curves[task][algo] = wallclock_curve(runs) if wallclock else aggregate([run.team_return for run in runs])
    return curves


class Panel(NamedTuple):
    """One axes of a figure: its title, its curves by algorithm, and legend names that replace the registry's."""

    title: str
    curves: Mapping[str, Curve]
    labels: Mapping[str, str] = {}


def task_panels(curves: Mapping[str, Mapping[str, Curve]]) -> list[list[Panel]]:
    """Fig. 2's layout: one row, one panel per task (paper order)."""
    # Returns: higher is better on every task.
    return [[Panel(task_label(task, steps_direction=False), curves[task]) for task in sorted(curves, key=task_sort_key)]]


def ablation_panels(curves: Mapping[str, Mapping[str, Curve]]) -> list[list[Panel]]:
    """
    Fig. 5's layout: a row per task with ablation runs, a panel per ablation group found on it.

    Each panel holds the group's arms and the algorithm they ablate, named "(default)" there, since every
    arm changes one setting of it.
    """
    rows = []
    for task in sorted(curves, key=task_sort_key):
        by_group: dict[str, dict[str, Curve]] = defaultdict(dict)
        for algo, curve in curves[task].items():
            spec = ALGOS.get(algo)
            if spec is None or spec.ablation_group is None or spec.ablation_of is None:
                continue
            by_group[spec.ablation_group][algo] = curve
            if spec.ablation_of in curves[task]:
                by_group[spec.ablation_group][spec.ablation_of] = curves[task][spec.ablation_of]
        groups = [group for group in ABLATION_GROUPS if group in by_group]
        row = []
        for letter, group in zip("abcdefgh", groups, strict=False):
            bases = {ALGOS[algo].ablation_of for algo in by_group[group]} & set(by_group[group])
            title = f"({letter}) {group.capitalize()}, {task_label(task, steps_direction=False)}"
            row.append(Panel(title, by_group[group], {base: f"{label(base)} (default)" for base in bases if base}))
        if row:
            rows.append(row)
    return rows


def algorithm_colors(rows: Sequence[Sequence[Panel]]) -> dict[str, str]:
    """
    One Matplotlib cycle colour per algorithm of the figure, in registry order: a panel that lacks some algorithms
    (pistonball_6 before every row has run) would otherwise give its first line the first colour, another
    algorithm's in the next panel.
    """
    algos = sorted({algo for row in rows for panel in row for algo in panel.curves}, key=algo_sort_key)
    return {algo: f"C{index % 10}" for index, algo in enumerate(algos)}


def plot_panels(
    rows: Sequence[Sequence[Panel]], path: str | Path, title: str, smooth: int, xlabel: str = "Training episodes"
) -> Path:
    """
    A grid of panels (rows may differ in length), one line and standard-error band per algorithm, and each seed's
    own line, thin, where the curves have them (then on a log x axis: wall-clock curves); saved as PNG.
    """
    n_columns = max(len(row) for row in rows)
    # At least 6.4 inches wide: the wall-clock figure's two-line title did not fit above one panel.
    figure = Figure(figsize=(max(4.2 * n_columns, 6.4), 3.4 * len(rows)), layout="constrained")
    grid = figure.subplots(len(rows), n_columns, squeeze=False)
    colors = algorithm_colors(rows)
    for axes, row in zip(grid, rows, strict=True):
        for ax in axes[len(row) :]:
            ax.set_visible(False)
        for ax, panel in zip(axes, row, strict=False):
            for algo in sorted(panel.curves, key=algo_sort_key):
                curve = panel.curves[algo]
                name = seed_label(panel.labels.get(algo, label(algo)), curve.n_seeds)
                (line,) = ax.plot(curve.x, curve.mean, label=name, color=colors[algo])
                ax.fill_between(curve.x, curve.mean - curve.sem, curve.mean + curve.sem, color=line.get_color(), alpha=0.25)
                for x, y in curve.seeds:
                    ax.plot(x, y, color=line.get_color(), alpha=0.35, linewidth=0.6)
                if curve.seeds:
                    ax.set_xscale("log")
            ax.set_title(panel.title, fontsize="medium")
            ax.set_xlabel(xlabel)
            ax.grid(alpha=0.3)
            ax.legend(fontsize="small")
        axes[0].set_ylabel(f"Average team return ({smooth}-episode mean)")
    figure.suptitle(title)
    figure.savefig(path, dpi=120)
    return Path(path)


def make_plots(
    log_folders: Sequence[str | Path],
    out: str | Path = "benchmarks/results",
    smooth: int = DEFAULT_SMOOTH,
    algos: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
) -> list[Path]:
    """
    Write ``fig2_returns.png``, ``fig2_returns_wallclock.png`` and, when ablation runs exist, ``fig5_ablations.png``
    into ``out``.

    :param log_folders: Roots of run folders
    :param out: Output folder (created)
    :param smooth: Episodes of the trailing mean applied to each run's returns
    :param algos: Only these algorithms (None: all found)
    :param tasks: Only these tasks (None: all found)
    :return: The files written
    """
    if smooth < 1:
        raise ValueError(f"smooth must be >= 1, got {smooth}.")
    curves = _select(load_curves(log_folders, smooth), algos, tasks)
    if not curves:
        raise ValueError(f"No run folders with episodes under {[str(folder) for folder in log_folders]}.")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    written = []
    main = _select(curves, algos, tasks, main_only=True)
    if main:
        title = "Average team return vs training episodes"
        written.append(plot_panels(task_panels(main), out / "fig2_returns.png", title, smooth))
        title = (
            "Average team return vs seconds of training\n"
            "(mean and band up to each algorithm's shortest seed; thin lines: each seed)"
        )
        wallclock = task_panels(_select(load_curves(log_folders, smooth, wallclock=True), algos, tasks, main_only=True))
        xlabel = "Seconds of training (wall clock, log scale)"
        written.append(plot_panels(wallclock, out / "fig2_returns_wallclock.png", title, smooth, xlabel))
    ablations = ablation_panels(curves)
    if ablations:
        title = "Ablations: team return vs training episodes"
        written.append(plot_panels(ablations, out / "fig5_ablations.png", title, smooth))
    else:
        print("No ablation runs (registry entries with ablation_of) found: fig5_ablations.png not written.")
    return written


def _ablation_of(algo: str) -> str | None:
    """The algorithm that ``algo`` ablates (None: not an ablation, or not registered)."""
    spec = ALGOS.get(algo)
    return spec.ablation_of if spec is not None else None


def _select(
    curves: Mapping[str, Mapping[str, Curve]],
    algos: Sequence[str] | None,
    tasks: Sequence[str] | None,
    main_only: bool = False,
) -> dict[str, dict[str, Curve]]:
    """The curves of ``algos`` on ``tasks`` (None: all), without the ablations with ``main_only``; no empty task."""
    chosen = {
        task: {
            algo: curve
            for algo, curve in by_algo.items()
            if (algos is None or algo in algos) and not (main_only and _ablation_of(algo) is not None)
        }
        for task, by_algo in curves.items()
        if tasks is None or task in tasks
    }
    return {task: by_algo for task, by_algo in chosen.items() if by_algo}
