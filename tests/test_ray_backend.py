"""The Ray backend of ``sweep``, against a real two-CPU Ray instance that this module starts: same run folders as
the local backend, finished runs skipped, jobs whose worker dies resubmitted, failures reported, command line."""

import signal
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import psutil
import pytest
import yaml

from sb3_clwpo.experiments.__main__ import main
from sb3_clwpo.experiments.runs import folders
from sb3_clwpo.experiments.runs.jobs import Job, JobResult
from sb3_clwpo.experiments.runs.local_backend import LocalBackend
from sb3_clwpo.experiments.runs.ray_backend import BACKEND_FAILURE, RayBackend, job_cpus
from sb3_clwpo.experiments.runs.sweep import load_sweep, make_backend, run_sweep
from tests.conftest import TINY_TRAIN

ray = pytest.importorskip("ray")

# One intra-op thread per training, as the local sweep test gives its subprocess.
JOB_ENV = {"OMP_NUM_THREADS": "1"}
EPISODES = 2
HEADER = "episode,steps,team_return,env_steps,wall_seconds\n"

# The script in front of a `ScriptedJob`'s train command: note the attempt; on the first one, leave a half-written run
# folder and kill the Ray worker (this process's parent, with SIGKILL) or this process (SIGTERM); else become train.
SCRIPT = """\
import os, signal, sys, time
attempts, kill_first, run_folder, train = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
with open(attempts, "a") as file:
    file.write(f"{os.getpid()}\\n")
if kill_first != "none" and len(open(attempts).read().split()) == 1:
    os.makedirs(run_folder)
    with open(os.path.join(run_folder, "episodes.csv"), "w") as file:
        file.write(HEADER + "1,15,0.0,75,1.0\\n")
    if kill_first == "worker":
        os.kill(os.getppid(), signal.SIGKILL)
    else:
        os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(60)  # the backend must kill this process with its worker, or the retry would share its folder
os.execv(train[0], train)
""".replace("HEADER", repr(HEADER))


@dataclass(frozen=True)
class ScriptedJob(Job):
    """A job whose train command runs behind ``SCRIPT``, which notes its attempts in ``<folder>/attempts``."""

    folder: str = ""
    kill_first: str = "none"  # or "worker", "self"

    def __post_init__(self) -> None:
        Path(self.folder).mkdir(parents=True)
        (Path(self.folder) / "script.py").write_text(SCRIPT)

    @property
    def attempts_file(self) -> Path:
        return Path(self.folder) / "attempts"

    def command(self, log_folder: str | Path) -> list[str]:
        script = Path(self.folder) / "script.py"
        head = [sys.executable, str(script), str(self.attempts_file), self.kill_first]
        return [*head, str(self.path(log_folder)), *super().command(log_folder)]

    def attempts(self) -> list[int]:
        """The process ids of the attempts so far."""
        path = self.attempts_file
        return [int(pid) for pid in path.read_text().split()] if path.exists() else []


@dataclass(frozen=True)
class UnsharedJob(Job):
    """A job that exits 0 without a ``done`` that this process can see, as with a log folder that is not shared."""

    def command(self, log_folder: str | Path) -> list[str]:
        return [sys.executable, "-c", "pass"]


class RecordingRayBackend(RayBackend):
    """A ``RayBackend`` that notes the jobs it is given."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(env=JOB_ENV, **kwargs)
        self.jobs: list[Job] = []

    def run(self, jobs: Sequence[Job], log_folder: Path) -> list[JobResult]:
        self.jobs += jobs
        return super().run(jobs, log_folder)


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[None]:
    # address="local": a new instance of our own even if a cluster runs on this machine.
    ray.init(address="local", num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def tiny_jobs(tmp_path: Path) -> list[Job]:
    sweep_file = tmp_path / "tiny.yml"
    groups = [{"algos": [algo], "tasks": ["pistonball_5"], "hyperparams": TINY_TRAIN[algo]} for algo in ("masac", "ppo")]
    sweep_file.write_text(yaml.safe_dump({"episodes": EPISODES, "seeds": [0], "groups": groups}))
    return load_sweep(sweep_file)


def tree(log_folder: Path) -> set[str]:
    """The files under a log folder (the tensorboard event file named without its time, host and pid)."""
    names = set()
    for path in log_folder.rglob("*"):
        name = path.relative_to(log_folder).as_posix()
        names.add(name.split("events.out.tfevents")[0] + "events.out.tfevents" if "events.out.tfevents" in name else name)
    return names


def is_dead(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_ray_sweep_writes_the_local_run_folders_and_skips_finished_runs(ray_cluster: None, tmp_path: Path) -> None:
    jobs = tiny_jobs(tmp_path)
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert [result.returncode for result in run_sweep(jobs, local, LocalBackend(env=JOB_ENV))] == [0, 0]
    backend = RecordingRayBackend()
    results = run_sweep(jobs, remote, backend)
    assert [(result.job, result.returncode) for result in results] == [(job, 0) for job in jobs]
    assert all(folders.is_finished(job.path(remote)) for job in jobs)

    # The same folders and files; the same run (seeded), recorded with the same command up to the log folder.
    assert tree(remote) == tree(local)
    for job in jobs:
        for name in (folders.CONFIG, folders.COMMAND):
            assert (job.path(remote) / name).read_text() == (job.path(local) / name).read_text().replace(
                str(local), str(remote)
            )
        columns = ["episode", "steps", "team_return", "env_steps"]
        here, there = (pd.read_csv(job.path(folder) / folders.EPISODES)[columns] for folder in (local, remote))
        pd.testing.assert_frame_equal(here, there)
        assert yaml.safe_load((job.path(remote) / folders.DONE).read_text())["episodes"] == EPISODES

    # Again: every run is finished, so no job reaches Ray and no file changes.
    mtimes = {path: path.stat().st_mtime_ns for path in remote.rglob("*")}
    assert run_sweep(jobs, remote, backend) == []
    assert backend.jobs == jobs
    assert {path: path.stat().st_mtime_ns for path in remote.rglob("*")} == mtimes


def test_ray_sweep_resubmits_jobs_whose_worker_died_and_reports_failures(ray_cluster: None, tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    tiny = TINY_TRAIN["ppo"]
    flaky = ScriptedJob("ppo", "pistonball_5", 0, EPISODES, tiny, str(tmp_path / "flaky"), kill_first="worker")
    # image_size 0 is rejected when the env is built: train exits 2 (a usage error) after writing config.yml and
    # command.txt.
    failing = ScriptedJob("ppo", "pistonball_5", 1, EPISODES, {**tiny, "image_size": 0}, str(tmp_path / "failing"))
    unshared = UnsharedJob("ppo", "pistonball_5", 3, EPISODES)
    results = run_sweep([flaky, failing, unshared], logs, RecordingRayBackend())
    assert [(result.job, result.returncode) for result in results] == [(flaky, 0), (failing, 2), (unshared, BACKEND_FAILURE)]

    # The worker died on the first attempt, taking its process along; the second attempt deleted the
    # half-written folder and trained from scratch.
    first, _ = flaky.attempts()
    deadline = time.time() + 10
    while not is_dead(first) and time.time() < deadline:
        time.sleep(0.1)
    assert is_dead(first)
    assert folders.is_finished(flaky.path(logs))
    assert list(pd.read_csv(flaky.path(logs) / folders.EPISODES)["episode"]) == list(range(1, EPISODES + 1))
    # A train that fails is not run again, and its folder is not done.
    assert len(failing.attempts()) == 1
    assert {path.name for path in failing.path(logs).iterdir()} == {folders.CONFIG, folders.COMMAND}

    # With a single attempt a dead worker or a killed train is a failure, and the half-written folder is a cut-off run.
    lost = ScriptedJob("ppo", "pistonball_5", 2, EPISODES, tiny, str(tmp_path / "lost"), kill_first="worker")
    killed = ScriptedJob("ppo", "pistonball_5", 4, EPISODES, tiny, str(tmp_path / "killed"), kill_first="self")
    results = run_sweep([lost, killed], logs, RecordingRayBackend(max_attempts=1))
    assert [result.returncode for result in results] == [BACKEND_FAILURE, -signal.SIGTERM]
    for job in (lost, killed):
        assert len(job.attempts()) == 1
        assert job.path(logs).is_dir() and not folders.is_finished(job.path(logs))


def test_ray_backend_checks_its_settings(ray_cluster: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    jobs = tiny_jobs(tmp_path)
    assert [job_cpus(job) for job in jobs] == [1, 1]  # one process each
    assert job_cpus(Job("ppo", "pistonball_5", 0, 1, {"n_envs": 4, "num_cpus": 4})) == 4
    assert job_cpus(Job("clwpo_image", "pistonball_5", 0, 1, {"model_free_weight": 1.0})) == 1  # train reports the error
    assert RayBackend().cpus(jobs[0]) == 1 and RayBackend(cpus_per_job=2).cpus(jobs[0]) == 2
    # A job that no node can hold would wait forever.
    with pytest.raises(ValueError, match="--cpus-per-job"):
        RayBackend(cpus_per_job=3).run(jobs, tmp_path / "logs")
    assert not (tmp_path / "logs").exists()
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="--cpus-per-job"):
            RayBackend(cpus_per_job=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_attempts"):
        RayBackend(max_attempts=0)

    assert isinstance(make_backend("local"), LocalBackend) and make_backend("local", jobs=2).max_parallel == 2  # type: ignore[attr-defined]
    backend = make_backend("ray", address="auto", cpus_per_job=2)
    assert isinstance(backend, RayBackend) and (backend.address, backend.cpus_per_job) == ("auto", 2)
    with pytest.raises(ValueError, match="--address is a setting of the ray backend: add --backend ray"):
        make_backend("local", address="auto")
    with pytest.raises(ValueError, match="--cpus-per-job is a setting of the ray backend"):
        make_backend("local", cpus_per_job=2)
    with pytest.raises(ValueError, match="--jobs is a setting of the local backend"):
        make_backend("ray", jobs=2)
    with pytest.raises(ValueError, match="local, ray"):
        make_backend("slurm")

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ImportError, match=r'pip install "sb3_clwpo\[ray\]"'):
        RayBackend()


def test_sweep_command_line_backend_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    sweep_file = tmp_path / "tiny.yml"
    sweep_file.write_text(yaml.safe_dump({"episodes": 2, "algos": ["ppo"], "tasks": ["pistonball_5"]}))
    logs = str(tmp_path / "logs")
    # A dry run only prints the commands: no Ray instance is started.
    assert main(["sweep", str(sweep_file), "--log-folder", logs, "--backend", "ray", "--cpus-per-job", "2", "--dry-run"]) == 0
    assert "train --algo ppo --task pistonball_5 --seed 0" in capsys.readouterr().out

    for argv, message in (
        (["--address", "auto"], "--address is a setting of the ray backend: add --backend ray"),
        (["--backend", "ray", "--jobs", "2"], "--jobs is a setting of the local backend"),
        (["--backend", "ray", "--cpus-per-job", "0"], "argument --cpus-per-job: must be an integer >= 1, got '0'"),
        (["--backend", "ray", "--cpus-per-job", "two"], "argument --cpus-per-job: must be an integer >= 1"),
        (["--backend", "slurm"], "argument --backend: invalid choice: 'slurm'"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(["sweep", str(sweep_file), "--log-folder", logs, "--dry-run", *argv])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
    assert not Path(logs).exists()

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(SystemExit, match=r'error: The ray backend needs Ray: pip install "sb3_clwpo\[ray\]"'):
        main(["sweep", str(sweep_file), "--log-folder", logs, "--backend", "ray", "--dry-run"])
    assert main(["sweep", str(sweep_file), "--log-folder", logs, "--dry-run"]) == 0  # the local backend needs no Ray
