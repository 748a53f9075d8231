"""
Interquartile mean over seeds with a 95% stratified bootstrap interval (Agarwal et al., 2021).

The estimate is ``rliable.library.get_interval_estimates`` with ``rliable.metrics.aggregate_iqm``
(percentile intervals; one task per cell, so the stratified bootstrap resamples the seeds).

rliable 1.2 cannot always be imported: it needs ``arch`` < 8 (arch 8 dropped the ``random_state``
argument rliable passes), and arch 7 fails to import with pandas >= 3. Where the import fails, the same
computation runs in numpy (resample the seeds with replacement, 25%-trimmed mean of each resample,
percentiles of the resampled IQMs), with a warning that says how to get rliable back. The intervals
then differ from rliable's only by the random draws.
"""

import functools
import warnings
from collections.abc import Sequence
from types import ModuleType

import numpy as np
from scipy import stats


@functools.cache
def _rliable() -> tuple[ModuleType, ModuleType] | None:
    try:
        from rliable import library, metrics
    except Exception as error:  # arch 7 raises TypeError, not ImportError, under pandas 3
        warnings.warn(
            f"rliable could not be imported ({type(error).__name__}: {error}); computing the same IQM bootstrap "
            "in numpy. For rliable 1.2, install `arch<8` with `pandas<3`."
        )
        return None
    return library, metrics


def bootstrap_iqm(
    values: Sequence[float], reps: int = 2_000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float, float]:
    """The numpy computation: ``(iqm, low, high)`` of a percentile bootstrap over the values."""
    scores = np.asarray(values, dtype=np.float64)
    samples = np.random.default_rng(seed).choice(scores, size=(reps, len(scores)), replace=True)
    iqms = stats.trim_mean(samples, proportiontocut=0.25, axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(iqms, [tail, 100 - tail])
    return float(stats.trim_mean(scores, proportiontocut=0.25)), float(low), float(high)


def iqm_interval(
    values: Sequence[float], reps: int = 2_000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float, float]:
    """
    IQM of per-seed values with its bootstrap interval: ``(iqm, low, high)``.

    :param values: One value per seed (at least one)
    :param reps: Bootstrap replications
    :param seed: Seed of the bootstrap draws
    :param confidence: Coverage of the interval
    """
    if len(values) == 0:
        raise ValueError("The IQM needs at least one value.")
    modules = _rliable()
    if modules is None:
        return bootstrap_iqm(values, reps, seed, confidence)
    library, metrics = modules
    scores = {"runs": np.asarray(values, dtype=np.float64).reshape(-1, 1)}  # (n_runs, n_tasks=1)
    points, intervals = library.get_interval_estimates(
        scores,
        lambda matrix: np.array([metrics.aggregate_iqm(matrix)]),
        reps=reps,
        confidence_interval_size=confidence,
        random_state=np.random.RandomState(seed),
    )
    return float(points["runs"][0]), float(intervals["runs"][0, 0]), float(intervals["runs"][1, 0])
