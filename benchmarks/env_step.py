"""
Env steps per second of ``make_vec_env``'s pipeline, with the registry's envs against PettingZoo's ``parallel_env``.

The registry builds each task as PettingZoo's ``parallel_env`` does, except that ``aec_to_parallel`` no longer
renders the observation it drops at each agent's step (``common/tasks.py``, ``LastWithoutObservation``). Both run
here in one process, interleaved, on 4 copies of each task with 64x64 grayscale frames, 2 stacked, and the same
random actions: the pipeline every algorithm and SB3 PPO's parameter sharing share.

    python benchmarks/env_step.py | tee benchmarks/results/env_step.txt

Run it alone on the machine.
"""

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch as th
from pettingzoo.butterfly import cooperative_pong_v6, pistonball_v6
from pettingzoo.utils.env import ParallelEnv
from throughput import cpu_description, cpu_ticks, steal_report  # benchmarks/ is the script's folder, so it is on sys.path

from sb3_clwpo import make_vec_env
from sb3_clwpo.common.tasks import PIXEL_RENDER_MODE

# PettingZoo's own parallel_env with the registry's settings (what the registry rebuilds without the dropped frame).
PLAIN: dict[str, Callable[..., ParallelEnv]] = {
    "pistonball_5": lambda **_: pistonball_v6.parallel_env(
        n_pistons=5, continuous=False, max_cycles=125, render_mode=PIXEL_RENDER_MODE
    ),
    "cooperative_pong": lambda **_: cooperative_pong_v6.parallel_env(render_mode=PIXEL_RENDER_MODE),
}


def agent_steps_per_second(task: str | Callable[..., ParallelEnv], steps: int) -> float:
    env = make_vec_env(task, n_envs=4, seed=0, frame_stack=2, image_size=64)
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
    print("task             | agent-steps/s PettingZoo parallel_env | registry | ratio")
    for task, plain in PLAIN.items():
        rates: dict[str, list[float]] = {"plain": [], "registry": []}
        for _ in range(args.repeats):
            rates["plain"].append(agent_steps_per_second(plain, args.steps))
            rates["registry"].append(agent_steps_per_second(task, args.steps))
        before, after = (statistics.median(rates[key]) for key in ("plain", "registry"))
        print(f"{task:16s} | {before:37.1f} | {after:8.1f} | {after / before:5.2f}")
    print(steal_report(start_ticks))


if __name__ == "__main__":
    main()
