"""A run asked to stop (SIGINT, SIGTERM) checkpoints at its next env step, stops there and resumes."""

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
import yaml

from sb3_clwpo.experiments.runs import checkpoint, folders
from sb3_clwpo.experiments.runs.local_backend import LocalBackend
from sb3_clwpo.experiments.runs.stop_request import RunStopped, checkpoint_on_stop_signals
from sb3_clwpo.experiments.runs.sweep import load_sweep, run_sweep
from sb3_clwpo.experiments.runs.train import train
from tests.conftest import TINY_TRAIN
from tests.test_experiments import as_overrides


@pytest.fixture(autouse=True)
def python_ctrl_c_handler() -> Iterator[None]:
    """Python's own SIGINT handler, which these tests rely on: a shell that starts the suite in the background (``&``,
    ``nohup``) hands Python SIGINT ignored, and Python then leaves it ignored."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_first_signal_asks_second_one_stops_and_handlers_come_back() -> None:
    before = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    target = SimpleNamespace(stop_signal=None)
    with checkpoint_on_stop_signals(target):  # type: ignore[arg-type]
        signal.raise_signal(signal.SIGTERM)
        assert target.stop_signal == signal.SIGTERM
        # A second signal is delivered to the handler it had before: Python's Ctrl-C handler raises.
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert {signum: signal.getsignal(signum) for signum in before} == before
    # Without a checkpoint to stop at, the signals keep their handlers.
    with checkpoint_on_stop_signals(None):
        assert {signum: signal.getsignal(signum) for signum in before} == before


@pytest.mark.parametrize("algo", ["clwpo", "ppo"])
def test_stopped_run_checkpoints_at_the_next_env_step_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, algo: str
) -> None:
    on_step = checkpoint.RunCheckpoint._on_step
    saved_at: list[int] = []
    steps: list[int] = []
    save = checkpoint.RunCheckpoint.save

    def signal_after_episode_2(self: checkpoint.RunCheckpoint) -> bool:
        if self.counter.n_episodes == 2 and self.stop_signal is None:
            signal.raise_signal(signal.SIGTERM)  # a real signal, to the handler train installed
            steps.append(self.num_timesteps)
        return on_step(self)

    def recorded_save(self: checkpoint.RunCheckpoint) -> None:
        saved_at.append(self.counter.n_episodes)
        save(self)

    run = {"seed": 1, "episodes": 6, "hyperparams": as_overrides(TINY_TRAIN[algo]), "log_folder": tmp_path}
    handler = signal.getsignal(signal.SIGTERM)
    with monkeypatch.context() as patch:
        patch.setattr(checkpoint.RunCheckpoint, "_on_step", signal_after_episode_2)
        patch.setattr(checkpoint.RunCheckpoint, "save", recorded_save)
        with pytest.raises(RunStopped, match="stopped by SIGTERM after episode 2") as stopped:
            train(algo, "pistonball_5", **run)  # timed checkpoints every 15 minutes: none in this run
    assert signal.getsignal(signal.SIGTERM) == handler
    path = folders.run_dir(tmp_path, algo, "pistonball_5", 1)
    assert (stopped.value.run_dir, stopped.value.episodes) == (path, 2)
    # The step the signal came at is checkpointed, and training stops there.
    assert saved_at == [2] and len(steps) == 1 and not folders.is_finished(path)
    state = checkpoint.load_checkpoint(path)
    episodes = pd.read_csv(path / "episodes.csv")
    assert state is not None and state.episodes == 2 and len(episodes) == 2
    assert state.timesteps == steps[0] == episodes["env_steps"].iloc[-1]

    train(algo, "pistonball_5", **run)
    done = yaml.safe_load((path / "done").read_text())
    assert (done["episodes"], done["resumes"]) == (6, 1)
    assert list(pd.read_csv(path / "episodes.csv")["episode"]) == [1, 2, 3, 4, 5, 6]


def test_command_line_run_ends_by_the_signal_with_its_checkpoint(tmp_path: Path) -> None:
    overrides = as_overrides(TINY_TRAIN["masac"])
    command = [sys.executable, "-m", "sb3_clwpo.experiments", "train", "--algo", "masac", "--task", "pistonball_5"]
    command += ["--episodes", "1000", "--log-folder", str(tmp_path), "--no-progress-bar", "--hyperparams", *overrides]
    path = folders.run_dir(tmp_path, "masac", "pistonball_5", 0)
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.time() + 120
        log = path / folders.EPISODES
        while not log.exists() or len(log.read_text().splitlines()) < 2:  # the header and one episode
            assert process.poll() is None and time.time() < deadline, "train ended or logged no episode in 2 minutes"
            time.sleep(0.2)
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    # A parent (a shell, sweep, Ray) sees a run that a signal ended, and the run resumes from its checkpoint.
    assert process.returncode == -signal.SIGTERM, stderr
    assert "SIGTERM: the run writes its checkpoint at the next env step" in stderr
    assert "run the same command again to resume it" in stderr
    state = checkpoint.load_checkpoint(path)
    assert state is not None and state.episodes == len(pd.read_csv(path / folders.EPISODES)) >= 1
    assert not folders.is_finished(path)


def test_interrupted_sweep_leaves_its_running_job_checkpointed(tmp_path: Path) -> None:
    sweep_file = tmp_path / "long.yml"
    sweep = {"episodes": 1000, "seeds": [0], "algos": ["masac"], "tasks": ["pistonball_5"], "hyperparams": TINY_TRAIN["masac"]}
    sweep_file.write_text(yaml.safe_dump(sweep))
    logs = tmp_path / "logs"
    [job] = load_sweep(sweep_file)
    log = job.path(logs) / folders.EPISODES

    def ctrl_c_after_an_episode() -> None:
        deadline = time.time() + 120
        while (not log.exists() or len(log.read_text().splitlines()) < 2) and time.time() < deadline:
            time.sleep(0.2)
        os.kill(os.getpid(), signal.SIGINT)  # to the sweep only, as a terminal's Ctrl-C reaches it

    interrupter = threading.Thread(target=ctrl_c_after_an_episode)
    interrupter.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_sweep([job], logs, LocalBackend(env={"OMP_NUM_THREADS": "1"}))
    finally:
        interrupter.join()
    state = checkpoint.load_checkpoint(job.path(logs))
    assert state is not None and state.episodes == len(pd.read_csv(log)) >= 1
    assert not folders.is_finished(job.path(logs))
