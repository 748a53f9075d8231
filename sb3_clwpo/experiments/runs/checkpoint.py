"""
Checkpoints of a run in progress, so that ``train`` resumes a run that was cut off instead of starting it again.

A run of 1K cooperative-pong episodes can outlast the machine it started on (a time-limited machine, a preempted cluster
node). ``RunCheckpoint`` writes ``<run>/checkpoint/`` at the first team-episode end after every ``every_seconds`` of
training (and at once when SIGINT or SIGTERM asks the run to stop, ``stop_request``): the model (SB3's ``save``),
its replay buffer (SB3's ``save_replay_buffer``, for off-policy algorithms, through gzip), a copy of the logger's
``progress.csv`` (and of its parts from earlier resumes) and ``state.yml`` with the episode count, timesteps,
elapsed wall-clock and the evaluations so far. Each checkpoint is written beside the last one and swapped in by
renames, the previous one deleted last, and ``state.yml`` is written last: a checkpoint without it is not one.
``train`` reads it back with ``load_checkpoint``.

A checkpoint is self-contained, so a run resumes on another machine from a copy of its run folder: the replay buffer
is gzipped because pixel buffers are mostly empty or repeated frames (cooperative pong's 50K-step buffer: 821 MB as a
pickle, about 1.5 MB gzipped while a fifth full), and the progress files travel inside it because ``tb/`` may not.

What a resumed run does differently from an uninterrupted one (so the two are not identical for a seed): the
env copies start new episodes (the episodes in progress at the checkpoint are dropped, and so are the
episodes and evaluations logged after it), the envs and the model's random generators are reseeded with
``resumed_seed``, and the logger's ``progress.csv`` is written in parts that ``merge_progress`` joins when the
run finishes.
"""

import csv
import gzip
import io
import os
import shutil
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_clwpo.common.evaluation import TeamEvalCallback
from sb3_clwpo.experiments.runs import folders

CHECKPOINT = "checkpoint"
PARTIAL = "checkpoint.partial"
PREVIOUS = "checkpoint.previous"
# Every folder a checkpoint may leave in a run folder (a cut can fall while any of them exists).
FOLDERS = (CHECKPOINT, PARTIAL, PREVIOUS)
STATE = "state.yml"
MODEL = "model.zip"
REPLAY_BUFFER = "replay_buffer.pkl.gz"
# Earlier checkpoints (before 3c2626b) pickled the buffer uncompressed; they still resume.
REPLAY_BUFFER_UNCOMPRESSED = "replay_buffer.pkl"
PROGRESS = "progress"  # the checkpoint's copy of tb/progress.csv and tb/progress.part*.csv
# gzip level 6: on pong frames a third the size of level 1 in about the same time (4.8 against 4.5 s for 821 MB).
COMPRESS_LEVEL = 6
# Seeds of a resumed run's envs and generators: far from any seed a protocol uses.
RESUME_SEED_OFFSET = 100_003


class CheckpointState(NamedTuple):
    """What ``state.yml`` holds."""

    episodes: int  # team episodes logged (episodes.csv rows)
    timesteps: int  # the model's num_timesteps
    wall_seconds: float  # training time so far
    resumes: int  # how many times the run has been resumed before this checkpoint was written
    evaluations: dict[str, list[Any]]  # TeamEvalCallback's timesteps, results and ep_lengths so far


def resumed_seed(seed: int, resumes: int) -> int:
    """The seed of a run's envs and generators after its ``resumes``-th resume (``seed`` itself when never resumed)."""
    return seed + RESUME_SEED_OFFSET * resumes


class RunCheckpoint(BaseCallback):
    """
    Write the run's checkpoint at the first team-episode end after every ``every_seconds`` of training, and at the
    first env step after ``stop_signal`` is set (``stop_request.checkpoint_on_stop_signals``), where training stops.

    :param run_dir: The run folder (the checkpoint goes in its ``checkpoint/``)
    :param counter: The callback that logs episodes (``n_episodes`` and its ``clock``)
    :param eval_callback: The run's evaluation callback (its results so far are saved)
    :param every_seconds: Minimum training time between two checkpoints
    :param resumes: Times the run has been resumed so far
    """

    def __init__(
        self, run_dir: Path, counter: Any, eval_callback: TeamEvalCallback, every_seconds: float, resumes: int = 0
    ) -> None:
        super().__init__()
        if every_seconds < 0:
            raise ValueError(f"every_seconds must be >= 0, got {every_seconds}.")
        self.run_dir, self.counter, self.eval_callback = Path(run_dir), counter, eval_callback
        self.every_seconds, self.resumes = every_seconds, resumes
        self._last = 0.0
        self._last_episodes = 0
        self.stop_signal: int | None = None

    def _on_training_start(self) -> None:
        self._last, self._last_episodes = time.time(), self.counter.n_episodes

    def _on_step(self) -> bool:
        # Only at an episode end, so that the episode log and the checkpoint agree on what has been logged; not at
        # the last one, where training stops and the checkpoint would be deleted unread.
        episodes, wanted = self.counter.n_episodes, self.counter.max_episodes
        unfinished = wanted is None or episodes < wanted
        if self.stop_signal is not None and unfinished:
            # Any step will do: the env copies restart their episodes on resume, whether or not one just ended.
            self.save()
            return False
        if unfinished and episodes > self._last_episodes and time.time() - self._last >= self.every_seconds:
            self.save()
        return True

    def save(self) -> None:
        """Write the checkpoint now (beside the previous one, then swapped in)."""
        final, partial = self.run_dir / CHECKPOINT, self.run_dir / PARTIAL
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        self.model.save(partial / MODEL)
        if isinstance(self.model, OffPolicyAlgorithm):
            # Through memory: SB3 takes only plain file and BytesIO handles, not a GzipFile.
            pickled = io.BytesIO()
            self.model.save_replay_buffer(pickled)
            with gzip.open(partial / REPLAY_BUFFER, "wb", compresslevel=COMPRESS_LEVEL) as file:
                file.write(pickled.getbuffer())
        copy_progress(self.run_dir / folders.TENSORBOARD, partial / PROGRESS)
        evaluations: dict[str, list[Any]] = {
            "timesteps": [int(x) for x in self.eval_callback.evaluations_timesteps],
            "results": [[float(r) for r in row] for row in self.eval_callback.evaluations_results],
            "ep_lengths": [[int(n) for n in row] for row in self.eval_callback.evaluations_length],
        }
        state = CheckpointState(
            self.counter.n_episodes,
            int(self.model.num_timesteps),
            self.counter.clock.elapsed_seconds,
            self.resumes,
            evaluations,
        )
        (partial / STATE).write_text(yaml.safe_dump(state._asdict(), sort_keys=False))
        # Two renames, the previous checkpoint deleted last: a cut at any point leaves a complete one.
        previous = self.run_dir / PREVIOUS
        shutil.rmtree(previous, ignore_errors=True)
        if final.exists():
            os.replace(final, previous)
        os.replace(partial, final)
        shutil.rmtree(previous, ignore_errors=True)
        self._last, self._last_episodes = time.time(), self.counter.n_episodes


def checkpoint_folder(run_dir: Path) -> Path | None:
    """The run's complete checkpoint folder: ``checkpoint/``, or the previous one if a cut fell between the renames."""
    for name in (CHECKPOINT, PREVIOUS):
        if (Path(run_dir) / name / STATE).exists():
            return Path(run_dir) / name
    return None


def load_checkpoint(run_dir: Path) -> CheckpointState | None:
    """The checkpoint's state, or None when the run folder has no complete checkpoint."""
    folder = checkpoint_folder(run_dir)
    if folder is None:
        return None
    return CheckpointState(**yaml.safe_load((folder / STATE).read_text()))


def restore_model(model_class: type[BaseAlgorithm], run_dir: Path, env: Any, seed: int) -> BaseAlgorithm:
    """
    The checkpoint's model on ``env``, with its replay buffer, ready for ``learn(..., reset_num_timesteps=False)``.

    :param model_class: The algorithm class that wrote the checkpoint
    :param run_dir: The run folder
    :param env: The (new) training env
    :param seed: Seed of the model's generators from here on (``resumed_seed``)
    """
    folder = checkpoint_folder(run_dir)
    if folder is None:
        raise FileNotFoundError(f"{run_dir} has no complete checkpoint to resume from.")
    model = model_class.load(folder / MODEL, env=env)
    if isinstance(model, OffPolicyAlgorithm):
        if (folder / REPLAY_BUFFER).exists():
            with gzip.open(folder / REPLAY_BUFFER, "rb") as file:
                model.load_replay_buffer(io.BytesIO(file.read()))
        else:
            model.load_replay_buffer(folder / REPLAY_BUFFER_UNCOMPRESSED)
        # The envs restart their episodes: the first observation after the reset is an episode's first row.
        needs_first_row = getattr(model.replay_buffer, "needs_first_row", None)
        if needs_first_row is not None:
            needs_first_row[:] = True
    # The saved last observation belongs to the old envs: learn() resets the new ones when it is None.
    model._last_obs = None  # type: ignore[assignment]
    model.set_random_seed(seed)
    return model


def truncate_episode_log(path: Path, episodes: int) -> None:
    """Keep the header and the first ``episodes`` rows of ``episodes.csv`` (what the checkpoint has seen)."""
    with open(path, newline="") as file:
        rows = list(csv.reader(file))
    with open(path, "w", newline="") as file:
        csv.writer(file).writerows(rows[: episodes + 1])


def restore_evaluations(eval_callback: TeamEvalCallback, state: CheckpointState) -> None:
    """Give the evaluation callback the checkpoint's results, so that ``evaluations.npz`` continues them."""
    eval_callback.evaluations_timesteps = list(state.evaluations["timesteps"])
    eval_callback.evaluations_results = [list(row) for row in state.evaluations["results"]]
    eval_callback.evaluations_length = [list(row) for row in state.evaluations["ep_lengths"]]
    if eval_callback.evaluations_results:
        eval_callback.best_mean_reward = float(max(np.mean(row) for row in eval_callback.evaluations_results))


def copy_progress(source: Path, target: Path) -> None:
    """Copy the progress files (``progress.csv``, ``progress.part*.csv``) of folder ``source`` that ``target`` lacks."""
    files = sorted(Path(source).glob("progress*.csv"))
    if files:
        Path(target).mkdir(parents=True, exist_ok=True)
    for file in files:
        if not (Path(target) / file.name).exists():
            shutil.copy2(file, Path(target) / file.name)


def restore_progress(run_dir: Path) -> None:
    """
    Give the run's ``tb/`` the checkpoint's progress files it lacks: a run folder copied to another machine without
    its ``tb/`` keeps the rows logged before the checkpoint.
    """
    folder = checkpoint_folder(run_dir)
    if folder is not None and (folder / PROGRESS).is_dir():
        copy_progress(folder / PROGRESS, Path(run_dir) / folders.TENSORBOARD)


def progress_part(tb_dir: Path, index: int) -> Path:
    """The ``index``-th part of a resumed run's ``progress.csv``: ``progress.part<index>.csv``."""
    return Path(tb_dir) / f"progress.part{index}.csv"


def set_aside_progress(tb_dir: Path, resumes: int, timesteps: int) -> None:
    """
    Move the logger's ``progress.csv`` to part ``resumes`` before a resume, keeping only its rows up to ``timesteps``
    (the checkpoint's): the new logger starts a fresh file.
    """
    current, part = Path(tb_dir) / "progress.csv", progress_part(tb_dir, resumes)
    if not current.exists():
        return
    if part.exists():
        # A second resume from the same checkpoint (the first one stopped before writing another): the part set
        # aside then already holds the rows up to the checkpoint, and the current file only that attempt's later ones.
        current.unlink()
        return
    with open(current, newline="") as file:
        reader = csv.DictReader(file)
        rows, fields = list(reader), list(reader.fieldnames or [])
    kept = [row for row in rows if not row.get("time/total_timesteps") or float(row["time/total_timesteps"]) <= timesteps]
    with open(part, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fields)
        writer.writeheader()
        writer.writerows(kept)
    current.unlink()


def merge_progress(tb_dir: Path) -> None:
    """Join the parts of a resumed run's ``progress.csv`` (and its last part) into one ``progress.csv``."""
    tb_dir = Path(tb_dir)
    parts = sorted(tb_dir.glob("progress.part*.csv"), key=lambda p: int(p.name[len("progress.part") : -len(".csv")]))
    if not parts:
        return
    current = tb_dir / "progress.csv"
    rows: list[dict[str, str]] = []
    fields: dict[str, None] = {}
    for path in [*parts, current] if current.exists() else parts:
        with open(path, newline="") as file:
            reader = csv.DictReader(file)
            fields.update(dict.fromkeys(reader.fieldnames or []))
            rows.extend(reader)
    with open(current, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(fields), restval="")
        writer.writeheader()
        writer.writerows(rows)
    for path in parts:
        path.unlink()
