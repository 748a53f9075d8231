"""
What the ``paper`` protocol (``experiments/protocols/paper.yml``: 2000 episodes, 5 seeds, four tasks, the Fig. 5
ablations) would cost, from the seconds the committed runs of another protocol took.

Per run of the paper protocol, ``2000 x seconds per episode``:

- where the log folder has runs of the algorithm on the task (default ``benchmarks/results/cpu``), their measured
  seconds per episode over all their episodes, the mean over seeds; the paper protocol's episodes 1001-2000 are
  taken to cost what episodes 1-1000 did;
- elsewhere (pistonball_6, pursuit): the algorithm's measured seconds per agent-step on pistonball_5 (cost is close
  to linear in the team, ``benchmarks/agent_scaling.py``), times the task's agents and the paper's mean episode
  steps over 2K episodes for that algorithm (Table 1; pursuit's episodes are 500 steps for every method);
- CLWPO's ablations cost what CLWPO does (``clwpo_masac``, without imagination, costs less: an upper bound);
- MAMBA: the paper protocol runs the reference's sizes, one update per finished team episode at
  ``--mamba-update-seconds`` each (127.0 and 129.4 s measured on the ``avx2`` CPU, ``docs/experiments.md``,
  "MAMBA's CPU sizes"), plus what collecting the episodes cost in the log folder's runs (which include their own,
  smaller updates: an over-estimate by at most those).

"Here" is one run after another on this 2-core machine; on a cluster of 2-core nodes, one run per node, the sweep
takes the total over the number of nodes, and never less than its longest run.

    python benchmarks/paper_protocol_cost.py | tee benchmarks/results/cpu/paper_protocol_cost.txt
"""

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

from sb3_clwpo.experiments.results.paper import PAPER_TABLE1
from sb3_clwpo.experiments.runs.folders import find_runs
from sb3_clwpo.experiments.runs.registry import get_spec
from sb3_clwpo.experiments.runs.sweep import load_sweep

# Agents per task in the paper's settings (common/tasks.py).
TASK_AGENTS = {"cooperative_pong": 2, "pistonball_5": 5, "pistonball_6": 6, "pursuit": 6, "pistonball": 20}
PURSUIT_STEPS = 500.0
REFERENCE_TASK = "pistonball_5"


def base_algo(algo: str) -> str:
    """The algorithm whose cost a registry entry has: CLWPO for its ablations."""
    return get_spec(algo).ablation_of or algo


def measured_costs(log_folder: Path) -> tuple[dict[tuple[str, str], float], dict[str, float], dict[str, str]]:
    """
    :return: seconds per episode by ``(algo, task)``, seconds per agent-step on the reference task by algo, and the
        CPU-time notes (runs, seeds) by ``(algo, task)``
    """
    per_episode: dict[tuple[str, str], list[float]] = collections.defaultdict(list)
    per_agent_step: dict[str, list[float]] = collections.defaultdict(list)
    for run in find_runs([log_folder]):
        episodes = run.episodes()
        if len(episodes.episode) == 0:
            continue
        seconds = float(episodes.wall_seconds[-1])
        per_episode[(run.algo, run.task)].append(seconds / len(episodes.episode))
        if run.task == REFERENCE_TASK:
            per_agent_step[run.algo].append(seconds / (float(episodes.steps.sum()) * TASK_AGENTS[run.task]))
    notes = {key: f"{len(values)} runs" for key, values in per_episode.items()}
    return (
        {key: float(np.mean(values)) for key, values in per_episode.items()},
        {algo: float(np.mean(values)) for algo, values in per_agent_step.items()},
        notes,
    )


def episode_seconds(
    algo: str,
    task: str,
    per_episode: dict[tuple[str, str], float],
    per_agent_step: dict[str, float],
    mamba_update_seconds: float,
) -> tuple[float, str]:
    """Seconds per episode of ``algo`` on ``task`` in the paper protocol, and where the figure comes from."""
    base = base_algo(algo)
    if (base, task) in per_episode:
        seconds, source = per_episode[(base, task)], "measured per episode"
    elif base in per_agent_step:
        paper_steps = PURSUIT_STEPS if task == "pursuit" else PAPER_TABLE1[2000][task][base][0]
        seconds = per_agent_step[base] * TASK_AGENTS[task] * paper_steps
        source = f"{REFERENCE_TASK} per agent-step x {TASK_AGENTS[task]} agents x {paper_steps:.0f} steps"
    else:
        raise ValueError(f"No runs of {base} on {task} or {REFERENCE_TASK} in the log folder.")
    if base == "mamba":
        seconds += mamba_update_seconds
        source += f" + {mamba_update_seconds:.0f} s update"
    return seconds, source


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--log-folder", type=Path, default=Path("benchmarks/results/cpu"), help="measured runs")
    parser.add_argument("--protocol", default="paper", help="the protocol to cost (a sweep name or file)")
    parser.add_argument("--mamba-update-seconds", type=float, default=128.2, help="one MAMBA update, reference sizes")
    parser.add_argument("--nodes", type=int, nargs="+", default=[10, 50], help="cluster sizes to report")
    args = parser.parse_args(argv)

    jobs = load_sweep(args.protocol)
    per_episode, per_agent_step, _ = measured_costs(args.log_folder)
    runs: dict[tuple[str, str], list[float]] = collections.defaultdict(list)
    sources: dict[tuple[str, str], str] = {}
    for job in jobs:
        seconds, sources[(job.algo, job.task)] = episode_seconds(
            job.algo, job.task, per_episode, per_agent_step, args.mamba_update_seconds
        )
        runs[(job.algo, job.task)].append(seconds * job.episodes)

    print(f"$ python benchmarks/paper_protocol_cost.py {' '.join(argv if argv is not None else sys.argv[1:])}".rstrip())
    print(f"protocol {args.protocol}: {len(jobs)} runs; costs from the runs in {args.log_folder}")
    # Nothing is timed here; the measured runs' folders do not record their CPU.
    print("CPU of the measured runs: this project's 2-core machines (not recorded in the run folders)")
    print()
    print(f"{'algo':20s} {'task':17s} {'runs':>4s} {'h per run':>9s}  source")
    total = 0.0
    for (algo, task), seconds in runs.items():
        total += sum(seconds)
        print(f"{algo:20s} {task:17s} {len(seconds):4d} {seconds[0] / 3600:9.1f}  {sources[(algo, task)]}")
    longest = max(max(seconds) for seconds in runs.values())
    without_mamba = sum(sum(s) for (algo, _), s in runs.items() if base_algo(algo) != "mamba")
    print()
    print(f"here, one run after another: {total / 3600:.0f} h ({total / 86400:.0f} days); without MAMBA "
          f"{without_mamba / 3600:.0f} h")  # fmt: skip
    for nodes in args.nodes:
        wall = max(total / nodes, longest)
        print(f"cluster of {nodes} 2-core nodes, one run each: at least {wall / 3600:.0f} h (longest run "
              f"{longest / 3600:.0f} h)")  # fmt: skip


if __name__ == "__main__":
    main()
