"""
Env steps per second of ``make_vec_env``'s pipeline against PettingZoo's ``parallel_env`` and SuperSuit's wrappers.

Two fixes, each of the frame that PettingZoo's ``aec_to_parallel`` computes and drops before each agent's step:
the registry builds each task as PettingZoo's ``parallel_env`` does but without rendering that frame
(``common/tasks.py``, ``LastWithoutObservation``), and ``make_vec_env`` does the same for the converter through
which SuperSuit runs its observation wrappers (colour reduction, resize, dtype) on a ``ParallelEnv``
(``without_dropped_frames``). Three pipelines run here in one process, interleaved, on 4 copies of each task with
64x64 grayscale frames, 2 stacked, and the same random actions: PettingZoo's ``parallel_env`` under SuperSuit's
wrappers as they are, the registry's env under them, and ``make_vec_env`` with both fixes (what every algorithm
runs on; the experiments' and the benchmarks' SB3 PPO have both fixes too).

    python benchmarks/profiling/env_step.py | tee -a benchmarks/results/hardware/profiling/env_step/<cpu>.txt

Run it alone on the machine.
"""

import argparse
import statistics
import time
from collections.abc import Callable

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import numpy as np
import torch as th
from pettingzoo.butterfly import cooperative_pong_v6, pistonball_v6
from pettingzoo.utils.env import ParallelEnv
from throughput import cpu_description, cpu_ticks, steal_report

from sb3_clwpo import make_vec_env
from sb3_clwpo.common import env_util
from sb3_clwpo.common.tasks import PIXEL_RENDER_MODE

# PettingZoo's own parallel_env with the registry's settings (what the registry rebuilds without the dropped frame).
PLAIN: dict[str, Callable[..., ParallelEnv]] = {
    "pistonball_5": lambda **_: pistonball_v6.parallel_env(
        n_pistons=5, continuous=False, max_cycles=125, render_mode=PIXEL_RENDER_MODE
    ),
    "cooperative_pong": lambda **_: cooperative_pong_v6.parallel_env(render_mode=PIXEL_RENDER_MODE),
}


def agent_steps_per_second(task: str | Callable[..., ParallelEnv], steps: int, wrapper_fix: bool = True) -> float:
    fix = env_util.without_dropped_frames
    if not wrapper_fix:  # SuperSuit's converter as it is
        env_util.without_dropped_frames = lambda env: env
    try:
        env = make_vec_env(task, n_envs=4, seed=0, frame_stack=2, image_size=64)
    finally:
        env_util.without_dropped_frames = fix
    env.reset()
    actions = np.random.default_rng(0).integers(0, 3, (steps, env.num_envs))
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    elapsed = time.perf_counter() - start
    env.close()
    return steps * env.num_envs / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="vector steps (4 team steps each) per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved measurements of each pipeline")
    args = parser.parse_args()
    start_ticks = cpu_ticks()
    print(f"machine: {cpu_description()}, torch {th.__version__}")
    print(f"{args.steps} vector steps of 4 copies per measurement, {args.repeats} interleaved repeats, median")
    print("agent-steps/s   | PettingZoo + SuperSuit | registry + SuperSuit | make_vec_env | / first | / second")
    for task, plain in PLAIN.items():
        pipelines = {"plain": (plain, False), "registry": (task, False), "make_vec_env": (task, True)}
        rates: dict[str, list[float]] = {name: [] for name in pipelines}
        for _ in range(args.repeats):
            for name, (factory, wrapper_fix) in pipelines.items():
                rates[name].append(agent_steps_per_second(factory, args.steps, wrapper_fix))
        first, second, ours = (statistics.median(rates[name]) for name in pipelines)
        print(f"{task:16s}| {first:22.1f} | {second:20.1f} | {ours:12.1f} | {ours / first:7.2f} | {ours / second:8.2f}")
    print(steal_report(start_ticks))


if __name__ == "__main__":
    main()
