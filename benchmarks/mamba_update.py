"""
How long one MAMBA update takes, and where it spends the time (torch profiler).

``benchmarks/throughput.py`` times MAMBA inside ``learn``, which at a couple of minutes per update on a 2-core CPU
does not finish in useful time; this script fills the replay buffer with random play instead, times two updates at
the shipped defaults and profiles a third. With ``--share-agent-params both`` it first times the same updates with
per-agent weights and with one set shared by all agents (same buffer contents, same run), then profiles the last.

    python benchmarks/mamba_update.py [--share-agent-params both] [--out benchmarks/results/mamba_update_profile.txt]
"""

import argparse
import time

import torch as th
from throughput import cpu_description, profile_update  # benchmarks/ is the script's folder, so it is on sys.path

from sb3_clwpo import MAMBA, make_vec_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/results/mamba_update_profile.txt")
    parser.add_argument(
        "--share-agent-params", choices=["default", "both"], default="default",
        help="time the shipped default only, or per-agent and shared weights one after the other",
    )  # fmt: skip
    args = parser.parse_args()

    variants: list[dict] = [{}] if args.share_agent_params == "default" else [{"share_agent_params": s} for s in (False, True)]
    for policy_kwargs in variants:
        # The yml's image pipeline (hyperparams/mamba.yml: one frame, the GRU carries the history).
        env = make_vec_env("pistonball_5", n_envs=4, seed=0, frame_stack=1, image_size=64)
        # learning_starts out of reach: learn() only plays randomly, so both variants store the same transitions.
        model = MAMBA("CnnPolicy", env, learning_starts=10**9, seed=0, policy_kwargs=policy_kwargs)
        start = time.perf_counter()
        model.learn(2600)  # a little more than one 125-step episode of each copy
        print(f"{policy_kwargs or 'defaults'}: collect 2600 agent-steps (random)", round(time.perf_counter() - start, 1), "s")
        for _ in range(2):
            start = time.perf_counter()
            model.train(gradient_steps=1, batch_size=model.batch_size)
            print(f"{policy_kwargs or 'defaults'}: one MAMBA update", round(time.perf_counter() - start, 1), "s", flush=True)
    print(cpu_description(), th.get_num_threads(), "threads")
    print(f"profile of the last variant ({policy_kwargs or 'defaults'}) -> {args.out}")
    profile_update(model, args.out)


if __name__ == "__main__":
    main()
