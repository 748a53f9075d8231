"""
How training speed scales with the number of agents: env-steps per second at 20 agents over that at 5.

Pistonball with 5 pistons (``pistonball_5``) and with 20 (``pistonball``, PettingZoo's default), one env copy, 64x64
grayscale, 2 stacked frames, each algorithm's defaults (small replay buffers: 20 agents' frames fill memory fast),
timed after ``learning_starts`` so that updates run. An env step is one step of the whole team (all agents act);
linear cost in the number of agents gives a ratio of 5 / 20 = 0.25. The last column is the share of ``learn``'s time
spent in ``train`` (the updates) at each size.

    python benchmarks/agent_scaling.py [--algos clwpo masac] [--set K:V ...] \\
        | tee -a benchmarks/results/hardware/agent_scaling/<cpu>.txt  # e.g. avx2.txt

``--set`` changes the algorithms' settings, as in ``throughput.py`` (e.g. earlier network sizes, to compare them
in the same run).

Run it alone on the machine.
"""

import argparse
import collections
import sys
import time
from typing import Any

import torch as th
from throughput import (  # benchmarks/ is the script's folder, so it is on sys.path
    cpu_description,
    cpu_ticks,
    steal_report,
    timed,
)

from sb3_clwpo import CLWPO, MASAC, make_vec_env
from sb3_clwpo.experiments.runs.config import parse_overrides

ALGOS = {"clwpo": CLWPO, "masac": MASAC}
TASKS = {"pistonball_5": 5, "pistonball": 20}


def env_steps_per_second(
    algo: str, task: str, learning_starts: int, measure: int, overrides: dict[str, Any]
) -> tuple[float, float]:
    """
    Team steps per second of ``learn`` over ``measure`` team steps, after ``learning_starts`` team steps of random play,
    and the share of that time spent in ``train`` (the updates; the rest is acting, env steps and the buffer).
    """
    n_agents = TASKS[task]
    env = make_vec_env(task, n_envs=1, seed=0, frame_stack=2, image_size=64)
    settings = {"buffer_size": 5_000, "learning_starts": learning_starts * n_agents, "seed": 0, **overrides}
    model = ALGOS[algo]("CnnPolicy", env, **settings)
    model.learn((learning_starts + 20) * n_agents)  # random play, then the first updates (allocations, kernels)
    totals: dict[str, float] = collections.defaultdict(float)
    model.train = timed(model.train, totals, "train")
    start_steps, start = model.num_timesteps, time.perf_counter()
    model.learn(measure * n_agents, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    env.close()
    return (model.num_timesteps - start_steps) / n_agents / seconds, totals["train"] / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    parser.add_argument("--learning-starts", type=int, default=200, help="team steps of random play")
    parser.add_argument("--measure", type=int, default=160, help="team steps timed")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY:VALUE", help="settings of every algorithm measured")
    args = parser.parse_args()
    overrides = parse_overrides(args.set)  # malformed items fail here, before any model is built
    start_ticks = cpu_ticks()
    print(f"$ python {' '.join(sys.argv)}")
    print(f"machine: {cpu_description()}, {th.get_num_threads()} torch threads, torch {th.__version__}")
    settings = f"with {overrides}" if overrides else "each algorithm's defaults"
    print(f"one copy, 64px gray, frame_stack 2, {settings} (precision: its 'auto')\n")
    print(f"{'algo':<6} {'env-steps/s 5 agents':>21} {'env-steps/s 20 agents':>22} {'20 / 5':>7} {'in updates 5 / 20':>18}")
    for algo in args.algos:
        (five, five_share), (twenty, twenty_share) = (
            env_steps_per_second(algo, task, args.learning_starts, args.measure, overrides) for task in TASKS
        )
        shares = f"{five_share:.0%} / {twenty_share:.0%}"
        print(f"{algo:<6} {five:>21.2f} {twenty:>22.2f} {twenty / five:>7.2f} {shares:>18}", flush=True)
    print(steal_report(start_ticks))


if __name__ == "__main__":
    main()
