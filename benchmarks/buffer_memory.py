"""
Memory and sampling-speed benchmark for ``MultiAgentSequenceReplayBuffer``.

Fills the buffer completely through ``add()`` with non-zero synthetic data (so every page is committed),
then compares the peak resident memory of the process with the raw size of the stored observations and
times ``sample()``. Target: ``peak RSS <= 1.1 * raw observation bytes + 1 GiB``.

Usage (defaults: the pistonball_5 layout)::

    python benchmarks/buffer_memory.py --buffer-size 100000 --n-agents 5 --n-copies 4 --obs-shape 1 64 64
"""

import argparse
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_clwpo.common.buffers import MultiAgentSequenceReplayBuffer

GIB = 1024**3


def current_rss_bytes() -> int:
    """Resident memory of this process now (Linux ``/proc``; falls back to the peak so far elsewhere)."""
    statm = Path("/proc/self/statm")
    if statm.exists():
        return int(statm.read_text().split()[1]) * resource.getpagesize()
    return peak_rss_bytes()


def peak_rss_bytes() -> int:
    """Peak resident memory of this process (``ru_maxrss`` is in KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024


def median_ms(fn: Callable[[], object], n_calls: int, n_warmup: int = 5) -> float:
    """
    Median wall time of ``fn()`` in milliseconds.

    :param fn: Function to time
    :param n_calls: Number of timed calls
    :param n_warmup: Untimed calls first, so that caches and allocator pools are warm
    """
    for _ in range(n_warmup):
        fn()
    times = []
    for _ in range(n_calls):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--buffer-size", type=int, default=100_000, help="total rows over all env copies")
    parser.add_argument("--n-agents", type=int, default=5)
    parser.add_argument("--n-copies", type=int, default=4)
    parser.add_argument("--obs-shape", type=int, nargs="+", default=[1, 64, 64], help="one agent's uint8 image (C H W)")
    parser.add_argument("--n-actions", type=int, default=3, help="size of the Discrete action space")
    parser.add_argument("--episode-length", type=int, default=500, help="steps between synthetic episode ends")
    parser.add_argument("--n-calls", type=int, default=50, help="timed sample() calls per setting")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # The buffer is single-threaded numpy: keep torch from spinning up threads on a shared machine
    th.set_num_threads(1)
    n_envs = args.n_agents * args.n_copies
    obs_shape = tuple(args.obs_shape)
    observation_space = spaces.Box(0, 255, shape=obs_shape, dtype=np.uint8)

    # A small pool of random non-zero frames, cycled through, so that filling costs copies rather than RNG time
    rng = np.random.default_rng(args.seed)
    pool = rng.integers(1, 256, size=(64, n_envs, *obs_shape), dtype=np.uint8)
    actions = rng.integers(0, args.n_actions, size=(64, n_envs))
    rewards = rng.standard_normal(size=(64, n_envs)).astype(np.float32)
    infos = [{"TimeLimit.truncated": True} for _ in range(n_envs)]
    no_infos: list[dict[str, bool]] = [{} for _ in range(n_envs)]

    rss_before = current_rss_bytes()
    buffer = MultiAgentSequenceReplayBuffer(
        args.buffer_size,
        observation_space,
        spaces.Discrete(args.n_actions),
        device="cpu",
        n_envs=n_envs,
        n_agents=args.n_agents,
    )
    raw_obs_bytes = buffer.observations.nbytes
    all_bytes = sum(
        arr.nbytes
        for arr in (buffer.observations, buffer.actions, buffer.rewards, buffer.is_first, buffer.terminated, buffer.truncated)
    )

    start = time.perf_counter()
    n_adds = 0
    while not buffer.full_per_copy.all():
        i = n_adds % len(pool)
        done = np.full(n_envs, (n_adds + 1) % args.episode_length == 0)
        buffer.add(pool[i], pool[(i + 1) % len(pool)], actions[i], rewards[i], done, infos if done[0] else no_infos)
        n_adds += 1
    fill_s = time.perf_counter() - start
    peak = peak_rss_bytes()

    sample_long_ms = median_ms(lambda: buffer.sample(16, seq_len=16), args.n_calls)
    sample_short_ms = median_ms(lambda: buffer.sample(256, seq_len=2), args.n_calls)

    target = 1.1 * raw_obs_bytes + GIB
    layout = f"{args.n_agents} agents x {args.n_copies} copies, obs {obs_shape} uint8, Discrete({args.n_actions})"
    lines = [
        "MultiAgentSequenceReplayBuffer memory benchmark",
        f"  layout                  : {layout}",
        f"  rows (total / per copy) : {buffer.size():,} / {buffer.capacity:,}",
        f"  fill                    : {n_adds:,} add() calls in {fill_s:.1f} s",
        f"  raw observation bytes   : {raw_obs_bytes / GIB:.3f} GiB ({raw_obs_bytes:,} B)",
        f"  all stored arrays       : {all_bytes / GIB:.3f} GiB",
        f"  RSS before the buffer   : {rss_before / GIB:.3f} GiB",
        f"  peak RSS (ru_maxrss)    : {peak / GIB:.3f} GiB",
        f"  peak / raw observations : {peak / raw_obs_bytes:.3f}",
        f"  target peak <= 1.1 * raw + 1 GiB = {target / GIB:.3f} GiB : {'PASS' if peak <= target else 'FAIL'}",
        f"  sample(16, seq_len=16)  : {sample_long_ms:.2f} ms median over {args.n_calls} calls",
        f"  sample(256, seq_len=2)  : {sample_short_ms:.2f} ms median over {args.n_calls} calls",
    ]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
