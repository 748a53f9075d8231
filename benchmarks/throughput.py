"""
Training throughput on pistonball_5: env steps per second while training, and seconds per update.

Compares the package's algorithms with SB3 ``PPO("CnnPolicy")`` on the SuperSuit parameter-sharing
pipeline (the usual way SB3 users train on PettingZoo), same task, same image pipeline, same machine,
same run. Steps are agent-steps (SB3's ``num_timesteps``) for every algorithm.

    python benchmarks/throughput.py [--algos masac ppo] [--measure-steps 4000] [--out benchmarks/results/throughput.txt]

For each off-policy algorithm it also times ``train(gradient_steps=k)`` alone with bf16 mixed precision on
and off (same weights, same buffer) and prints the ratio.
"""

import argparse
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import supersuit as ss
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from sb3_clwpo import MASAC, make_vec_env
from sb3_clwpo.common.envs import TASKS

TASK = "pistonball_5"


def ppo_env(n_envs: int, frame_stack: int, image_size: int, seed: int) -> Any:
    """The SuperSuit parameter-sharing pipeline of SB3 users: one shared policy over all agents."""
    env = TASKS[TASK]()
    env = ss.color_reduction_v0(env, "full")
    env = ss.resize_v1(env, image_size, image_size)
    env = ss.dtype_v0(env, np.uint8)
    if frame_stack > 1:
        env = ss.frame_stack_v1(env, frame_stack)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, n_envs, num_cpus=0, base_class="stable_baselines3")
    venv = VecMonitor(venv)
    venv.venv.venv.reset(seed=seed)
    return venv


def measure_learn(model: Any, warmup: int, measure: int) -> float:
    """Agent-steps per second of ``learn`` after ``warmup`` steps (so that training is under way)."""
    model.learn(warmup)
    start_steps, start = model.num_timesteps, time.perf_counter()
    model.learn(measure, reset_num_timesteps=False)
    return (model.num_timesteps - start_steps) / (time.perf_counter() - start)


def time_updates(model: Any, n_updates: int, mixed_precision: bool) -> float:
    """Median seconds of one ``train`` gradient step with mixed precision on or off."""
    model.policy.mixed_precision = mixed_precision
    model.train(gradient_steps=2, batch_size=model.batch_size)  # warm-up (allocations, oneDNN kernels)
    times = []
    for _ in range(n_updates):
        start = time.perf_counter()
        model.train(gradient_steps=1, batch_size=model.batch_size)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def build_off_policy(algo_class: type, **kwargs: Any) -> Callable[[argparse.Namespace], Any]:
    def build(args: argparse.Namespace) -> Any:
        env = make_vec_env(TASK, n_envs=args.n_envs, seed=0, frame_stack=args.frame_stack, image_size=args.image_size)
        return algo_class("CnnPolicy", env, learning_starts=args.learning_starts, seed=0, **kwargs)

    return build


def build_ppo(args: argparse.Namespace) -> Any:
    env = ppo_env(args.n_envs, args.frame_stack, args.image_size, seed=0)
    # SuperSuit's pistonball tutorial settings, scaled to a 2-core machine.
    return PPO("CnnPolicy", env, n_steps=128, batch_size=256, n_epochs=4, learning_rate=2.5e-4, seed=0)


ALGOS: dict[str, Callable[[argparse.Namespace], Any]] = {
    "masac": build_off_policy(MASAC),
    "ppo": build_ppo,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    parser.add_argument("--n-envs", type=int, default=4, help="env copies (x5 agents)")
    parser.add_argument("--frame-stack", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--learning-starts", type=int, default=2_000)
    parser.add_argument("--measure-steps", type=int, default=4_000, help="agent-steps timed for off-policy algorithms")
    parser.add_argument("--ppo-rollouts", type=int, default=3, help="PPO rollouts timed (n_steps x envs each)")
    parser.add_argument("--n-updates", type=int, default=20, help="updates timed per precision setting")
    args = parser.parse_args()

    lines = [
        f"$ python {' '.join(sys.argv)}",
        f"machine: {platform.processor() or platform.machine()}, {th.get_num_threads()} torch threads, torch {th.__version__}",
        f"task {TASK}, {args.n_envs} copies x 5 agents, {args.image_size}px gray, frame_stack {args.frame_stack}",
        "",
        f"{'algo':<8} {'agent-steps/s':>14} {'s/update bf16':>14} {'s/update fp32':>14} {'fp32/bf16':>10}",
    ]
    print("\n".join(lines), flush=True)
    speeds: dict[str, float] = {}
    for name in args.algos:
        th.manual_seed(0)
        model = ALGOS[name](args)
        if name == "ppo":
            per_rollout = model.n_steps * model.n_envs
            speeds[name] = measure_learn(model, per_rollout, args.ppo_rollouts * per_rollout)
            row = f"{name:<8} {speeds[name]:>14.1f} {'-':>14} {'-':>14} {'-':>10}"
        else:
            speeds[name] = measure_learn(model, args.learning_starts + 200, args.measure_steps)
            bf16 = time_updates(model, args.n_updates, True) if model.use_mixed_precision else float("nan")
            fp32 = time_updates(model, args.n_updates, False)
            row = f"{name:<8} {speeds[name]:>14.1f} {bf16:>14.3f} {fp32:>14.3f} {fp32 / bf16:>10.2f}"
        print(row, flush=True)
        lines.append(row)
        model.get_env().close()
    if "ppo" in speeds:
        lines.append("")
        for name, speed in speeds.items():
            if name != "ppo":
                lines.append(f"{name} / ppo env steps per second: {speed / speeds['ppo']:.2f}")
        print("\n".join(lines[-(len(speeds) - 1) :]))


if __name__ == "__main__":
    main()
