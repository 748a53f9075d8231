"""Puts ``benchmarks/`` on ``sys.path``, so that the profilers here import ``throughput`` as the scripts above do.

A profiler run as ``python benchmarks/profiling/<name>.py`` has this folder on ``sys.path`` (its siblings import
each other by name); importing this module first adds the folder above it, where ``throughput.py`` lives.
"""

import sys
from pathlib import Path

BENCHMARKS = str(Path(__file__).resolve().parents[1])
if BENCHMARKS not in sys.path:
    sys.path.insert(0, BENCHMARKS)
