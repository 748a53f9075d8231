"""
``sweep``: algorithms x tasks x seeds from a sweep file, run through a ``Backend``.

A sweep file (``protocols/<name>.yml``, or any path) is YAML::

    episodes: 300            # team episodes per run
    seeds: [0, 1, 2]         # a list, or a count n meaning 0..n-1
    hyperparams: {}          # overrides for every run (as ``train --hyperparams``)
    groups:                  # optional: several algos x tasks blocks, each may override the keys above
      - algos: [clwpo, masac]
        tasks: [pistonball_5]

Without ``groups`` the file itself is the one group (it then needs ``algos`` and ``tasks``). Jobs run
seed by seed (every algorithm and task on seed 0 first), so a sweep stopped half-way has comparable runs.

Resumable: a run whose folder has its ``done`` marker is skipped; any other run is given to the backend,
and ``train`` resumes a run that was cut off from its last checkpoint (written every 15 minutes of training),
or starts it again when it has none.

Backends implement ``jobs.Backend.run(jobs, log_folder)``: ``local_backend.LocalBackend`` runs ``train``
subprocesses on this machine, one at a time by default; ``ray_backend.RayBackend`` runs the same commands
(``Job.command``) as Ray tasks on a cluster. ``make_backend`` builds either from the ``sweep`` command
line's settings.
"""

import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from sb3_clwpo.common.tasks import TASKS
from sb3_clwpo.experiments.runs import folders
from sb3_clwpo.experiments.runs.checkpoint import checkpoint_folder
from sb3_clwpo.experiments.runs.config import deep_merge
from sb3_clwpo.experiments.runs.jobs import Backend, Job, JobResult
from sb3_clwpo.experiments.runs.local_backend import LocalBackend
from sb3_clwpo.experiments.runs.registry import ALGOS

# The YAMLs are package data of ``sb3_clwpo.experiments``, one folder above this sub-package.
PROTOCOLS_DIR = Path(__file__).parents[1] / "protocols"
_SETTINGS = {"episodes", "seeds", "hyperparams"}
_GROUP_KEYS = _SETTINGS | {"algos", "tasks"}
BACKENDS = ("local", "ray")


def make_backend(
    name: str = "local", jobs: int | None = None, address: str | None = None, cpus_per_job: int | None = None
) -> Backend:
    """
    The backend of ``sweep --backend NAME``, checking that the other settings belong to it.

    :param name: ``local`` (``LocalBackend``) or ``ray`` (``RayBackend``, needs ``pip install "sb3_clwpo[ray]"``)
    :param jobs: Runs at once on this machine (local only; default 1)
    :param address: Address of the Ray cluster (ray only; default: a local Ray instance)
    :param cpus_per_job: CPUs Ray reserves for each job (ray only; default: the job's env ``num_cpus``, at least 1)
    """
    if name == "local":
        for flag, value in (("--address", address), ("--cpus-per-job", cpus_per_job)):
            if value is not None:
                raise ValueError(f"{flag} is a setting of the ray backend: add --backend ray, or leave {flag} out.")
        return LocalBackend(1 if jobs is None else jobs)
    if name == "ray":
        if jobs is not None:
            raise ValueError(
                "--jobs is a setting of the local backend: with --backend ray the cluster's CPUs and --cpus-per-job "
                "decide how many runs go at once; leave --jobs out."
            )
        from sb3_clwpo.experiments.runs.ray_backend import RayBackend

        return RayBackend(address=address, cpus_per_job=cpus_per_job)
    raise ValueError(f"Unknown backend {name!r}; choose one of {', '.join(BACKENDS)}.")


def find_sweep_file(name: str | Path) -> Path:
    """A protocol name (``paper``, ``cpu``: ``protocols/<name>.yml``) or the path of a sweep file."""
    path = Path(name)
    if path.is_file():
        return path
    protocol = PROTOCOLS_DIR / f"{name}.yml"
    if protocol.is_file():
        return protocol
    known = sorted(file.stem for file in PROTOCOLS_DIR.glob("*.yml"))
    raise FileNotFoundError(f"No sweep file {str(name)!r} and no protocol of that name (protocols: {', '.join(known)}).")


def _seeds(value: Any) -> list[int]:
    if isinstance(value, int) and not isinstance(value, bool):
        return list(range(value))
    if isinstance(value, list) and all(isinstance(seed, int) for seed in value):
        return value
    raise ValueError(f"seeds must be a count or a list of ints, got {value!r}.")


def load_sweep(name: str | Path) -> list[Job]:
    """The jobs of a sweep file (see the module docstring), validated against the registry and the tasks."""
    path = find_sweep_file(name)
    with open(path) as file:
        spec = yaml.safe_load(file) or {}
    unknown = set(spec) - _GROUP_KEYS - {"groups"}
    if unknown:
        raise ValueError(f"{path}: unknown keys {sorted(unknown)} (allowed: {sorted(_GROUP_KEYS | {'groups'})}).")
    defaults = {key: spec[key] for key in _SETTINGS if key in spec}
    groups = spec.get("groups") or [{key: spec[key] for key in ("algos", "tasks") if key in spec}]
    ordered: dict[tuple[str, str, int], tuple[tuple[int, int, int, int], Job]] = {}
    for group_index, group in enumerate(groups):
        unknown = set(group) - _GROUP_KEYS
        missing = {"algos", "tasks"} - set(group)
        if unknown or missing:
            raise ValueError(f"{path}, group {group_index}: unknown keys {sorted(unknown)}, missing {sorted(missing)}.")
        settings = {**defaults, **group}
        settings["hyperparams"] = deep_merge(defaults.get("hyperparams") or {}, group.get("hyperparams") or {})
        if "episodes" not in settings:
            raise ValueError(f"{path}, group {group_index}: no `episodes`.")
        bad_algos = [algo for algo in group["algos"] if algo not in ALGOS]
        bad_tasks = [task for task in group["tasks"] if task not in TASKS]
        if bad_algos or bad_tasks:
            raise ValueError(
                f"{path}, group {group_index}: unknown algorithms {bad_algos} (registered: {list(ALGOS)}) "
                f"or tasks {bad_tasks} (known: {sorted(TASKS)})."
            )
        for seed_index, seed in enumerate(_seeds(settings.get("seeds", 1))):
            for task_index, task in enumerate(group["tasks"]):
                for algo_index, algo in enumerate(group["algos"]):
                    job = Job(algo, task, seed, int(settings["episodes"]), settings["hyperparams"])
                    key = (algo, task, seed)
                    if key in ordered and ordered[key][1] != job:
                        raise ValueError(f"{path}: {algo} on {task} seed {seed} appears twice with different settings.")
                    ordered.setdefault(key, ((seed_index, group_index, task_index, algo_index), job))
    return [job for _, job in sorted(ordered.values(), key=lambda entry: entry[0])]


def run_sweep(
    jobs: Sequence[Job], log_folder: str | Path = "logs", backend: Backend | None = None, dry_run: bool = False
) -> list[JobResult]:
    """
    Run the jobs that are not finished; return their results (empty for a dry run).

    :param jobs: The sweep's jobs
    :param log_folder: Root of the run folders
    :param backend: Where jobs run (default: ``LocalBackend()``, one at a time)
    :param dry_run: Only print what would run
    """
    log_folder = Path(log_folder)
    todo = [job for job in jobs if not folders.is_finished(job.path(log_folder))]
    # A cut-off run resumes from its checkpoint (``train`` checks that it is of the same configuration); one cut off
    # before its first checkpoint starts again.
    cut_off = [job for job in todo if job.path(log_folder).exists()]
    resuming = sum(1 for job in cut_off if checkpoint_folder(job.path(log_folder)) is not None)
    print(
        f"[sweep] {len(jobs)} runs: {len(jobs) - len(todo)} finished (skipped), {len(todo)} to run "
        f"({resuming} cut off, resuming from a checkpoint; {len(cut_off) - resuming} cut off before one, starting again).",
        flush=True,
    )
    if dry_run:
        for job in todo:
            print(shlex.join(job.command(log_folder)))
        return []
    results = (backend or LocalBackend()).run(todo, log_folder)
    failed = [result for result in results if result.returncode != 0]
    print(f"[sweep] {len(results) - len(failed)} runs finished, {len(failed)} failed.", flush=True)
    for result in failed:
        print(f"[sweep] failed (exit {result.returncode}): {shlex.join(result.job.command(log_folder))}", flush=True)
    return results
