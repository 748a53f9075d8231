"""
Team metrics: numbers an env reports about the team's episode beside its return (pursuit: the evaders caught).

The protocol, kept free of heavy imports so that the task registry (``common/tasks.py``, which produces them) and the
vec envs and episode logs (which read them) can share it: an env puts a dict of numbers under
``info["team_metrics"]`` in every agent's step info; ``MultiAgentVecEnv`` copies the last step's values of a
finished copy into its team episode record, whose own keys (``r``, ``l``, ``t``) no metric may take.
"""

import numbers
from collections.abc import Mapping
from typing import Any

TEAM_METRICS_KEY = "team_metrics"
EPISODE_RECORD_KEYS = ("r", "l", "t")


def numeric_team_metrics(info: Mapping[str, Any]) -> dict[str, float | int]:
    """
    The numbers among ``info["team_metrics"]`` (none when the env reports none), as Python ``int`` or ``float``.

    Values that are not numbers are left out: the episode record and the CSV logs hold numbers only. A metric named as
    one of the record's own keys (``r``, ``l``, ``t``) would overwrite the team return, length or time: an error.
    """
    metrics = info.get(TEAM_METRICS_KEY) or {}
    clashes = sorted(set(metrics) & set(EPISODE_RECORD_KEYS))
    if clashes:
        raise ValueError(f"Team metrics {clashes} clash with the episode record's keys {EPISODE_RECORD_KEYS}; rename them.")
    return {
        name: int(value) if isinstance(value, numbers.Integral) else float(value)
        for name, value in metrics.items()
        if isinstance(value, numbers.Real)
    }
