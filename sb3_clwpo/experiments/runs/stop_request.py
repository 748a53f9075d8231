"""
Stopping a run on request without losing its training: SIGINT (Ctrl-C) or SIGTERM (``kill``, a cluster's
preemption notice, a machine's time running out) makes ``train`` write its checkpoint at the next env step and stop there,
instead of dying with up to ``checkpoint_minutes`` of training since the last checkpoint lost.

- ``checkpoint_on_stop_signals``: while ``learn`` runs, the first such signal only asks the run's ``RunCheckpoint``
  to checkpoint and stop at the next env step (after the update in progress); a second one stops at once, as the
  signal does without the handler (the last checkpoint written stays, so the run still resumes from there).
- ``RunStopped``: what ``train`` raises when it stopped that way (no ``done``: the run resumes with the same command).
- ``exit_by_signal``: how the command line ends then, by the signal itself, so that a parent (a shell, ``sweep``'s
  local backend, the Ray backend, which resubmits runs that a signal ended) sees a run that was stopped, not one
  that failed.
"""

import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any, NoReturn, Protocol

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopTarget(Protocol):
    """What the handler sets: ``RunCheckpoint.stop_signal``."""

    stop_signal: int | None


class RunStopped(Exception):
    """
    ``train`` stopped on a signal, after writing the run's checkpoint.

    :param run_dir: The run folder
    :param signum: The signal that asked for the stop
    :param episodes: Team episodes trained (and checkpointed)
    """

    def __init__(self, run_dir: Path, signum: int, episodes: int) -> None:
        self.run_dir, self.signum, self.episodes = Path(run_dir), signum, episodes
        super().__init__(
            f"{run_dir}: stopped by {signal.Signals(signum).name} after episode {episodes}, its checkpoint written; "
            "run the same command again to resume it."
        )


@contextmanager
def checkpoint_on_stop_signals(target: StopTarget | None) -> Iterator[None]:
    """
    Turn the first SIGINT or SIGTERM into ``target.stop_signal = signum`` while the block runs.

    Signal handlers can only be set in the main thread: elsewhere (a ``train`` called from a worker thread), and
    when ``target`` is None (a run without checkpoints, which has nothing to stop at), the signals keep their handlers.

    :param target: The run's ``RunCheckpoint``, or None
    """
    if target is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}

    def request_stop(signum: int, frame: FrameType | None) -> None:
        if target.stop_signal is not None:
            # The second signal: deliver it again under the handler it had before (Ctrl-C: KeyboardInterrupt).
            signal.signal(signum, previous[signum])
            signal.raise_signal(signum)
            return
        target.stop_signal = signum
        print(
            f"{signal.Signals(signum).name}: the run writes its checkpoint at the next env step and stops there "
            "(send it again to stop at once).",
            file=sys.stderr,
            flush=True,
        )

    for stop_signal in STOP_SIGNALS:
        signal.signal(stop_signal, request_stop)
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def exit_by_signal(signum: int) -> NoReturn:
    """End this process by ``signum`` under its default action (exit status ``-signum`` to a parent)."""
    sys.stdout.flush()
    sys.stderr.flush()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)
    raise SystemExit(128 + signum)  # only if the signal's default action did not end the process
