"""
``LocalBackend``: run a sweep's jobs as ``train`` subprocesses on this machine.

One job at a time by default: the 2-core machines cannot run two trainings without slowing both.
``ray_backend.RayBackend`` runs the same commands (``Job.command``) as Ray tasks on a cluster.
"""

import os
import shlex
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from sb3_clwpo.experiments.runs.jobs import Job, JobResult


class LocalBackend:
    """
    Run jobs as ``train`` subprocesses on this machine, ``max_parallel`` at a time, in order.

    A ``KeyboardInterrupt`` (Ctrl-C) stops the running jobs and is raised again: each is sent SIGTERM, writes its
    checkpoint at its next env step and stops there (its folder stays without ``done``, so the next sweep resumes
    it); a second Ctrl-C while they do stops them at once. The jobs run in sessions of their own, so that a
    terminal's Ctrl-C reaches them only through the sweep, once.

    :param max_parallel: Jobs running at once
    :param env: Environment variables set for the jobs, over this process's (e.g. ``OMP_NUM_THREADS``)
    :param poll_seconds: How often running jobs are checked when several run at once
    """

    def __init__(self, max_parallel: int = 1, env: Mapping[str, str] | None = None, poll_seconds: float = 1.0) -> None:
        if max_parallel < 1:
            raise ValueError(f"max_parallel must be >= 1, got {max_parallel}.")
        self.max_parallel = max_parallel
        self.env = {**os.environ, **(env or {})}
        self.poll_seconds = poll_seconds

    def run(self, jobs: Sequence[Job], log_folder: Path) -> list[JobResult]:
        pending = list(jobs)
        running: list[tuple[Job, subprocess.Popen, float]] = []
        results: list[JobResult] = []
        try:
            while pending or running:
                while pending and len(running) < self.max_parallel:
                    job = pending.pop(0)
                    print(
                        f"[sweep] {len(results) + len(running) + 1}/{len(jobs)}: {shlex.join(job.command(log_folder))}",
                        flush=True,
                    )
                    process = subprocess.Popen(job.command(log_folder), env=self.env, start_new_session=True)
                    running.append((job, process, time.time()))
                for entry in list(running):
                    job, process, start = entry
                    # One job at a time: wait for it; several: poll them all.
                    returncode = process.wait() if self.max_parallel == 1 else process.poll()
                    if returncode is not None:
                        running.remove(entry)
                        results.append(JobResult(job, returncode, time.time() - start))
                if running:
                    time.sleep(self.poll_seconds)
        except KeyboardInterrupt:
            print("[sweep] interrupted: the running jobs checkpoint and stop (Ctrl-C again: at once).")
            _stop(running)
            raise
        return results


def _stop(running: Sequence[tuple[Job, subprocess.Popen, float]]) -> None:
    """Ask each running ``train`` to stop (SIGTERM) and wait; at a second Ctrl-C, ask again, which stops them at once."""
    for _, process, _ in running:
        process.terminate()
    try:
        for _, process, _ in running:
            process.wait()
    except KeyboardInterrupt:
        for _, process, _ in running:
            if process.poll() is None:
                process.terminate()
        for _, process, _ in running:
            process.wait()
