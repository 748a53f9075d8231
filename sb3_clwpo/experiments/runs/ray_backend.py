"""
``RayBackend``: run a sweep's jobs as Ray tasks, on a Ray cluster or on a local one it starts.

Each job is one Ray task that reserves the job's CPUs and runs the job's ``train`` command
(``Job.command``) as a subprocess on the worker, exactly as ``LocalBackend`` runs it on this machine: the
run folders and their files are the same. Which jobs run is decided by ``run_sweep`` (finished runs are
skipped before the backend sees them), and ``train`` itself deletes a folder left by a run that was cut off.

- **Shared log folder.** The workers write the run folders, and this process reads their ``done``
  markers: on a cluster the log folder must be on a filesystem every node mounts at the same path (NFS,
  Lustre, ...). The folder is given to ``train`` as an absolute path, so ``command.txt`` records it so. A
  worker that cannot see the folder, or a run that ends without its ``done`` being visible here, is
  reported as failed (exit status ``BACKEND_FAILURE``) instead of silently writing runs no one reads.
- **Workers that die.** A task whose worker or node dies (``WorkerCrashedError``, ``NodeDiedError``, Ray's
  out-of-memory killer, ...) and a ``train`` killed by a signal are resubmitted, up to ``max_attempts``
  attempts in all. Resubmitting is safe because of the ``done`` rule: a retry of a run that finished
  skips it, a retry of a run that was cut off resumes it from its last checkpoint (or starts it again). A
  ``train`` that exits with an error is reported failed at once: running it again would fail the same way.
- **No orphans.** The ``train`` subprocess is killed by the kernel when its worker dies (Linux's
  ``PR_SET_PDEATHSIG``), so a retry never shares a run folder with a training left over from the
  previous attempt.
- **Output.** ``train``'s output goes to the worker's stdout and stderr, which Ray streams to this process
  with the job's name as prefix (``(masac/pistonball_5/seed_0 pid=...)``) and keeps in each node's Ray
  logs (``/tmp/ray/session_latest/logs``).

Ray is an optional dependency (``pip install "sb3_clwpo[ray]"``), imported only when a ``RayBackend`` is made.
"""

import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_clwpo.experiments.runs import folders
from sb3_clwpo.experiments.runs.config import ENV_SECTION, resolve_hyperparams
from sb3_clwpo.experiments.runs.jobs import Job, JobResult

# Exit status of a job that ``train`` gave none for, or whose result cannot be trusted: its worker died on
# every attempt, the task itself failed, or the log folder is not shared. Like ssh's 255 for its own errors.
BACKEND_FAILURE = 255

# Run as ``python -c _DIE_WITH_PARENT PARENT_PID COMMAND...`` on the worker: ask Linux to SIGKILL this process
# when its parent (the Ray worker) dies, then become COMMAND (exec keeps that setting). ``preexec_fn`` could do it
# without the extra interpreter, but is unsafe in a multi-threaded parent such as a Ray worker.
_DIE_WITH_PARENT = """\
import ctypes, os, signal, sys
if sys.platform.startswith("linux"):
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != int(sys.argv[1]):  # the worker died before prctl took effect
        sys.exit(1)
os.execvp(sys.argv[2], sys.argv[2:])
"""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise ImportError(
            'The ray backend needs Ray: pip install "sb3_clwpo[ray]" (or pip install "ray[default]").'
        ) from error
    return ray


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def job_name(job: Job) -> str:
    """``algo/task/seed_<n>``: the Ray task's name, which prefixes the job's output."""
    return f"{job.algo}/{job.task}/seed_{job.seed}"


def job_cpus(job: Job) -> int:
    """
    The CPUs a training of ``job`` keeps busy: one (its env copies step in its own process), or its env's
    ``num_cpus`` when the copies run in that many worker processes.
    """
    try:
        env = resolve_hyperparams(job.algo, job.task, job.hyperparams).get(ENV_SECTION) or {}
    except ValueError:
        # Bad overrides fail this job's train, which reports them; they must not stop the whole sweep here.
        return 1
    num_cpus = env.get("num_cpus") or 0
    return max(1, num_cpus) if _is_int(num_cpus) else 1


def _make_train_task() -> Callable[[list[str], str, str, Mapping[str, str], str], tuple[int, float, str]]:
    """
    The body of a job's Ray task.

    It is made inside this function so that cloudpickle ships it by value: the worker then runs it with the
    standard library alone, instead of importing ``sb3_clwpo`` (and torch) into every Ray worker when the
    ``train`` subprocess imports them anyway.
    """

    def run_train(
        command: list[str], driver_python: str, log_folder: str, env: Mapping[str, str], header: str
    ) -> tuple[int, float, str]:
        node = socket.gethostname()
        if not os.path.isdir(log_folder):
            print(
                f"[sweep] the log folder {log_folder} does not exist on node {node}: on a cluster it must be on a "
                "filesystem that every node mounts at the same path.",
                file=sys.stderr,
                flush=True,
            )
            return BACKEND_FAILURE, 0.0, node
        if command and command[0] == driver_python:
            # The worker's own Python (the one Ray runs, with sb3_clwpo installed): the driver's need not exist here.
            command = [sys.executable, *command[1:]]
        print(f"[sweep] {header} on {node}: {shlex.join(command)}", flush=True)
        start = time.time()
        # stdout and stderr are the worker's, which Ray streams to the driver and keeps in its logs.
        process = subprocess.run(
            [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *command], env={**os.environ, **env}, check=False
        )
        return process.returncode, time.time() - start, node

    return run_train


class RayBackend:
    """
    Run jobs as Ray tasks, each reserving its CPUs, resubmitting those whose worker died (see the module docstring).

    If Ray is not initialised yet, ``run`` connects to ``address`` (or starts a local Ray instance) and shuts
    the connection down at the end; a Ray already initialised in this process is used as it is.

    :param address: Address of the Ray cluster, as ``ray.init`` takes it (``auto``: the cluster that
        ``ray start`` started on this node; ``HOST:6379``; ``ray://HOST:10001``); None: ``ray.init``'s
        default, a local Ray instance on this machine unless ``RAY_ADDRESS`` is set
    :param cpus_per_job: CPUs reserved for each job (None: ``job_cpus(job)``, the job's own setting); Ray
        runs as many jobs at once as the cluster's CPUs allow, and sets ``OMP_NUM_THREADS`` to this number
        on the worker unless it is set there already
    :param max_attempts: Attempts per job when its worker dies or its ``train`` is killed by a signal
    :param env: Environment variables set for the jobs, over the worker's
    :param init_kwargs: More keyword arguments for ``ray.init`` (e.g. ``num_cpus`` of a local instance)
    """

    def __init__(
        self,
        address: str | None = None,
        cpus_per_job: int | None = None,
        max_attempts: int = 3,
        env: Mapping[str, str] | None = None,
        init_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        if cpus_per_job is not None and (not _is_int(cpus_per_job) or cpus_per_job < 1):
            raise ValueError(f"cpus_per_job (--cpus-per-job) must be an int >= 1, got {cpus_per_job!r}; pass e.g. 1.")
        if not _is_int(max_attempts) or max_attempts < 1:
            raise ValueError(f"max_attempts must be an int >= 1, got {max_attempts!r}.")
        # Fail now, with the install command, rather than when the sweep starts.
        _import_ray()
        self.address = address
        self.cpus_per_job = cpus_per_job
        self.max_attempts = max_attempts
        self.env = dict(env or {})
        self.init_kwargs = dict(init_kwargs or {})

    def cpus(self, job: Job) -> int:
        """The CPUs reserved for ``job``."""
        return self.cpus_per_job if self.cpus_per_job is not None else job_cpus(job)

    def run(self, jobs: Sequence[Job], log_folder: Path) -> list[JobResult]:
        """Run ``jobs`` to their end on the Ray cluster; their results, in the order of ``jobs``."""
        if not jobs:
            return []
        ray = _import_ray()
        started_here = not ray.is_initialized()
        if started_here:
            ray.init(address=self.address, **self.init_kwargs)
        try:
            return self._run(ray, jobs, Path(log_folder).resolve())
        finally:
            if started_here:
                ray.shutdown()

    def _check_feasible(self, ray: Any, jobs: Sequence[Job]) -> None:
        # Ray would keep a task that no node can hold pending forever, with only a warning in its log.
        largest = max((node["Resources"].get("CPU", 0.0) for node in ray.nodes() if node["Alive"]), default=0.0)
        needed = max(self.cpus(job) for job in jobs)
        if needed > largest:
            raise ValueError(
                f"Jobs need {needed} CPUs each, but the largest node of the Ray cluster has {largest:g}: "
                "lower --cpus-per-job (or the jobs' num_cpus), or add a node with more CPUs."
            )

    def _run(self, ray: Any, jobs: Sequence[Job], log_folder: Path) -> list[JobResult]:
        self._check_feasible(ray, jobs)
        # The workers check that they see this folder (it must be shared on a cluster), so it must exist.
        log_folder.mkdir(parents=True, exist_ok=True)
        lost_worker = tuple(
            getattr(ray.exceptions, name)
            for name in ("WorkerCrashedError", "NodeDiedError", "LocalRayletDiedError", "OutOfMemoryError", "ObjectLostError")
            if hasattr(ray.exceptions, name)
        )
        task = ray.remote(_make_train_task())
        # ObjectRef -> (index of the job, attempt, submission time)
        pending: dict[Any, tuple[int, int, float]] = {}

        def submit(index: int, attempt: int) -> None:
            job = jobs[index]
            # max_retries=0: resubmission is done below, where it is bounded, logged and also covers signals.
            ref = task.options(num_cpus=self.cpus(job), max_retries=0, name=job_name(job)).remote(
                job.command(log_folder),
                sys.executable,
                str(log_folder),
                self.env,
                f"{index + 1}/{len(jobs)} (attempt {attempt}/{self.max_attempts})",
            )
            pending[ref] = (index, attempt, time.time())

        print(
            f"[sweep] {len(jobs)} jobs to Ray ({ray.cluster_resources().get('CPU', 0):g} CPUs in the cluster), "
            f"log folder {log_folder}",
            flush=True,
        )
        for index in range(len(jobs)):
            submit(index, 1)
        results: dict[int, JobResult] = {}
        try:
            while pending:
                [ref], _ = ray.wait(list(pending), num_returns=1)
                index, attempt, submitted = pending.pop(ref)
                job, name = jobs[index], job_name(jobs[index])
                node = "?"
                try:
                    returncode, seconds, node = ray.get(ref)
                except lost_worker as error:
                    reason = f"its worker died ({type(error).__name__})"
                    returncode, seconds = BACKEND_FAILURE, time.time() - submitted
                except ray.exceptions.RayError as error:
                    # The task itself failed (not train): running it again would fail the same way.
                    print(f"[sweep] {name}: the Ray task failed: {error}", file=sys.stderr, flush=True)
                    returncode, seconds, reason = BACKEND_FAILURE, time.time() - submitted, ""
                else:
                    # A signal is how an outside failure ends train (the kernel's OOM killer, a preempted node).
                    reason = f"train was killed by {_signal_name(-returncode)}" if returncode < 0 else ""
                if reason and attempt < self.max_attempts:
                    print(f"[sweep] {name}: {reason} on attempt {attempt}/{self.max_attempts}; resubmitting.", flush=True)
                    submit(index, attempt + 1)
                    continue
                if reason:
                    # The exit status stays that of the last attempt: BACKEND_FAILURE, or -N for signal N.
                    print(f"[sweep] {name}: {reason} on every one of {self.max_attempts} attempts.", flush=True)
                elif returncode == 0 and not folders.is_finished(job.path(log_folder)):
                    print(
                        f"[sweep] {name} finished on node {node}, but {job.path(log_folder) / folders.DONE} is not visible "
                        "here: the log folder must be on a filesystem every node shares.",
                        file=sys.stderr,
                        flush=True,
                    )
                    returncode = BACKEND_FAILURE
                results[index] = JobResult(job, returncode, seconds)
                print(
                    f"[sweep] {len(results)}/{len(jobs)} ended: {name}, exit {returncode} after {seconds:.1f} s on {node}.",
                    flush=True,
                )
        except KeyboardInterrupt:
            # force=True kills the workers, and with them their train subprocesses: the folders stay without
            # `done`, so the next sweep restarts those runs.
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return [results[index] for index in sorted(results)]
