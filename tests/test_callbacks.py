"""The episode logs' training clock: it counts only time inside learn() and continues across learn() calls."""

import pytest

from sb3_clwpo.common import callbacks
from sb3_clwpo.common.callbacks import TrainingClock


def test_training_clock_counts_training_time_only(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(callbacks.time, "time", lambda: now[0])
    clock = TrainingClock()
    assert clock.elapsed_seconds == 0.0
    clock.start()
    now[0] = 103.0
    assert clock.elapsed_seconds == 3.0
    clock.start()  # a second start (another learn() callback event) does not restart the count
    clock.stop()
    now[0] = 200.0  # between learn() calls: not counted
    assert clock.elapsed_seconds == 3.0
    clock.start()
    now[0] = 202.5
    assert clock.elapsed_seconds == 5.5
    # A run resumed from a checkpoint continues from the checkpoint's count, while running or not.
    clock.elapsed_seconds = 40.0
    now[0] = 203.5
    assert clock.elapsed_seconds == 41.0
    clock.stop()
    resumed = TrainingClock()
    resumed.elapsed_seconds = 41.0
    resumed.start()
    now[0] = 205.5
    assert resumed.elapsed_seconds == 43.0
