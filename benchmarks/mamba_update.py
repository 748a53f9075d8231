"""
How long one MAMBA update takes, and where it spends the time (torch profiler).

``benchmarks/throughput.py`` times MAMBA inside ``learn``, which at a couple of minutes per update on a 2-core CPU
does not finish in useful time; this script fills the replay buffer with random play instead, times two updates at
the shipped defaults and profiles a third.

    python benchmarks/mamba_update.py [--out benchmarks/results/mamba_update_profile.txt]
"""

import argparse
import time

import torch as th
from throughput import cpu_description, profile_update  # benchmarks/ is the script's folder, so it is on sys.path

from sb3_clwpo import MAMBA, make_vec_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/results/mamba_update_profile.txt")
    args = parser.parse_args()

    env = make_vec_env("pistonball_5", n_envs=4, seed=0, frame_stack=2, image_size=64)
    model = MAMBA("CnnPolicy", env, learning_starts=10**9, seed=0)  # never trains inside learn: random play only
    start = time.perf_counter()
    model.learn(2600)  # a little more than one 125-step episode of each copy
    print("collect 2600 agent-steps (random)", round(time.perf_counter() - start, 1), "s", flush=True)
    for _ in range(2):
        start = time.perf_counter()
        model.train(gradient_steps=1, batch_size=model.batch_size)
        print("one MAMBA update", round(time.perf_counter() - start, 1), "s", flush=True)
    print(cpu_description(), th.get_num_threads(), "threads")
    profile_update(model, args.out)


if __name__ == "__main__":
    main()
