"""
Training throughput on pistonball_5: env steps per second while training, and seconds per update.

Compares the package's algorithms with SB3 ``PPO("CnnPolicy")`` on the SuperSuit parameter-sharing
pipeline (the usual way SB3 users train on PettingZoo), same task, same image pipeline, same machine,
same run. Steps are agent-steps (SB3's ``num_timesteps``) for every algorithm.

    python benchmarks/throughput.py [--algos masac mappo ppo] [--measure-steps 4000] \\
        | tee -a benchmarks/results/hardware/throughput/<cpu>.txt  # e.g. avx2.txt

``mappo`` runs MAPPO with the experiments' settings (``hyperparams/mappo.yml``), ``mappo_reference`` with the
reference implementation's (separate actor and value encoders, 15 epochs of one minibatch); ``mamba`` runs MAMBA
at the reference's sizes (its defaults), ``mamba_cpu`` as the ``cpu`` protocol runs it (its group's smaller
windows and imagination batch, one update per two team episodes, one frame: ``protocols/cpu.yml``).
``--set key:value ...`` changes the package's off-policy algorithms' settings (``masac``, ``clwpo``, ``mamba``,
``mamba_cpu``), as ``experiments train --hyperparams`` does, to time a screened variant beside the defaults.

For each off-policy algorithm it also times ``train(gradient_steps=k)`` alone with bf16 mixed precision on
and off (same weights, same buffer) and prints the ratio.
"""

import argparse
import functools
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure

from sb3_clwpo import CLWPO, MAMBA, MAPPO, MASAC, make_vec_env
from sb3_clwpo.experiments.runs.config import parse_overrides, read_hyperparams, resolve_hyperparams, split_hyperparams
from sb3_clwpo.experiments.runs.parameter_sharing import make_parameter_sharing_env
from sb3_clwpo.experiments.runs.sweep import load_sweep

TASK = "pistonball_5"


def timed(function: Callable[..., Any], totals: dict[str, float], label: str) -> Callable[..., Any]:
    """``function`` that adds its wall-clock to ``totals[label]``."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        result = function(*args, **kwargs)
        totals[label] += time.perf_counter() - start
        return result

    return wrapper


def measure_learn(model: Any, warmup: int, measure: int) -> float:
    """Agent-steps per second of ``learn`` after ``warmup`` steps (so that training is under way)."""
    model.learn(warmup)
    start_steps, start = model.num_timesteps, time.perf_counter()
    model.learn(measure, reset_num_timesteps=False)
    return (model.num_timesteps - start_steps) / (time.perf_counter() - start)


def update_times(model: Any, n_updates: int, batch_size: int | None = None) -> list[float]:
    """Seconds of each of ``n_updates`` ``train`` gradient steps on ``batch_size`` windows (default: the model's)."""
    batch_size = model.batch_size if batch_size is None else batch_size
    times = []
    for _ in range(n_updates):
        start = time.perf_counter()
        model.train(gradient_steps=1, batch_size=batch_size)
        times.append(time.perf_counter() - start)
    return times


def time_updates(model: Any, n_updates: int) -> float:
    """Median seconds of one ``train`` gradient step."""
    model.train(gradient_steps=2, batch_size=model.batch_size)  # warm-up (allocations, oneDNN kernels)
    return float(np.median(update_times(model, n_updates)))


def build_off_policy(algo_class: type, **kwargs: Any) -> Callable[..., Any]:
    def build(args: argparse.Namespace, **overrides: Any) -> Any:
        env = make_vec_env(TASK, n_envs=args.n_envs, seed=0, frame_stack=args.frame_stack, image_size=args.image_size)
        settings = {**kwargs, **args.overrides, **overrides}
        return algo_class("CnnPolicy", env, learning_starts=args.learning_starts, seed=0, **settings)

    return build


def fp32_twin(build: Callable[..., Any], model: Any, args: argparse.Namespace) -> Any:
    """The same model (weights and replay buffer) with mixed precision off, to time updates in fp32."""
    twin = build(args, mixed_precision=False)
    twin.policy.load_state_dict(model.policy.state_dict())
    twin.replay_buffer = model.replay_buffer
    twin.num_timesteps = model.num_timesteps
    twin.set_logger(configure(None, []))  # train() outside learn() needs a logger
    return twin


def profile_update(model: Any, path: str) -> None:
    """Write where one update spends its time (torch profiler, sorted by total CPU time)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        model.train(gradient_steps=1, batch_size=model.batch_size)
    with open(path, "w") as file:
        file.write(f"One {type(model).__name__} update (batch {model.batch_size}), torch.profiler, CPU\n")
        file.write(prof.key_averages().table(sort_by="cpu_time_total", row_limit=30))


def build_mappo(args: argparse.Namespace) -> Any:
    """MAPPO with the experiments' pistonball_5 settings (``hyperparams/mappo.yml``), on the package's env pipeline."""
    env = make_vec_env(TASK, n_envs=args.n_envs, seed=0, frame_stack=args.frame_stack, image_size=args.image_size)
    _, _, algo_kwargs = split_hyperparams(read_hyperparams("mappo", TASK))
    return MAPPO(env=env, seed=0, **algo_kwargs)


def build_mappo_reference(args: argparse.Namespace) -> Any:
    """MAPPO at the reference's settings (separate encoders, 15 epochs of one minibatch, 200 steps): the before."""
    env = make_vec_env(TASK, n_envs=args.n_envs, seed=0, frame_stack=args.frame_stack, image_size=args.image_size)
    return MAPPO("CnnPolicy", env, seed=0, policy_kwargs={"share_features_extractor": False})


def build_mamba_cpu(args: argparse.Namespace, **overrides: Any) -> Any:
    """MAMBA as the ``cpu`` protocol trains it: its group's sizes over ``hyperparams/mamba.yml`` (frame stack 1)."""
    (job,) = [job for job in load_sweep("cpu") if (job.algo, job.task, job.seed) == ("mamba", TASK, 0)]
    env_kwargs, _, algo_kwargs = split_hyperparams(resolve_hyperparams("mamba", TASK, job.hyperparams))
    env_kwargs["image_size"] = args.image_size
    env = make_vec_env(TASK, seed=0, **env_kwargs)
    return MAMBA(env=env, seed=0, **{**algo_kwargs, "learning_starts": args.learning_starts, **args.overrides, **overrides})


def build_ppo(args: argparse.Namespace) -> Any:
    # The experiments' SB3 PPO pipeline (SuperSuit parameter sharing), seeded at its first reset.
    env, _ = make_parameter_sharing_env(TASK, args.n_envs, seed=0, image_size=args.image_size, frame_stack=args.frame_stack)
    # SuperSuit's pistonball tutorial settings, scaled to a 2-core machine.
    return PPO("CnnPolicy", env, n_steps=128, batch_size=256, n_epochs=4, learning_rate=2.5e-4, seed=0)


ALGOS: dict[str, Callable[..., Any]] = {
    "masac": build_off_policy(MASAC),
    "clwpo": build_off_policy(CLWPO),
    "mamba": build_off_policy(MAMBA),
    "mamba_cpu": build_mamba_cpu,
    "mappo": build_mappo,
    "mappo_reference": build_mappo_reference,
    "ppo": build_ppo,
}
ON_POLICY = ("mappo", "mappo_reference", "ppo")


def cpu_description() -> str:
    """The CPU model and whether it has AMX / AVX512-BF16 (what bf16 autocast speed depends on)."""
    try:
        with open("/proc/cpuinfo") as file:
            info = file.read()
    except OSError:
        return platform.processor() or platform.machine()
    model = next((line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name")), "?")
    flags = next((line.split(":", 1)[1].split() for line in info.splitlines() if line.startswith("flags")), [])
    return f"{model}, amx_bf16={'amx_bf16' in flags}, avx512_bf16={'avx512_bf16' in flags}"


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) CPU ticks since boot from ``/proc/stat``; (0, 0) where it cannot be read."""
    try:
        with open("/proc/stat") as file:
            fields = [int(value) for value in file.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    # user nice system idle iowait irq softirq steal guest guest_nice; guest time is already counted in user.
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_report(start: tuple[int, int]) -> str:
    """The share of CPU time the hypervisor took from this VM since ``start`` (``cpu_ticks()``)."""
    steal, total = (now - then for now, then in zip(cpu_ticks(), start, strict=True))
    if total <= 0:
        return "CPU steal: not measured (no /proc/stat)"
    # A shared host inflates every wall-clock figure; ratios of settings timed alternately in one run hold better.
    return f"CPU steal (time the hypervisor gave to other VMs) during this run: {steal / total:.0%}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
    parser.add_argument("--n-envs", type=int, default=4, help="env copies (x5 agents)")
    parser.add_argument("--frame-stack", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--learning-starts", type=int, default=2_000)
    parser.add_argument("--measure-steps", type=int, default=4_000, help="agent-steps timed for off-policy algorithms")
    parser.add_argument("--ppo-rollouts", type=int, default=3, help="PPO and MAPPO rollouts timed (n_steps x envs each)")
    parser.add_argument("--n-updates", type=int, default=20, help="updates timed per precision setting")
    parser.add_argument("--profile-dir", default=None, help="write a profile of one update of each off-policy algorithm here")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY:VALUE", help="settings of masac, clwpo, mamba, mamba_cpu")
    args = parser.parse_args()
    args.overrides = parse_overrides(args.set)  # malformed items fail here, before any model is built
    start_ticks = cpu_ticks()

    header = [
        f"$ python {' '.join(sys.argv)}",
        f"machine: {cpu_description()}, {th.get_num_threads()} torch threads, torch {th.__version__}",
        f"task {TASK}, {args.n_envs} copies x 5 agents, {args.image_size}px gray, frame_stack {args.frame_stack}"
        + (f"; masac, clwpo, mamba and mamba_cpu with {args.overrides}" if args.overrides else ""),
        "",
        f"{'algo':<8} {'agent-steps/s':>14} {'s/update bf16':>14} {'s/update fp32':>14} {'fp32/bf16':>10}",
    ]
    print("\n".join(header), flush=True)
    speeds: dict[str, float] = {}
    for name in args.algos:
        th.manual_seed(0)
        model = ALGOS[name](args)
        if name in ON_POLICY:
            per_rollout = model.n_steps * model.n_envs
            speeds[name] = measure_learn(model, per_rollout, args.ppo_rollouts * per_rollout)
            row = f"{name:<8} {speeds[name]:>14.1f} {'-':>14} {'-':>14} {'-':>10}"
        else:
            speeds[name] = measure_learn(model, args.learning_starts + 200, args.measure_steps)
            bf16 = time_updates(model, args.n_updates) if model.use_mixed_precision else float("nan")
            fp32 = time_updates(fp32_twin(ALGOS[name], model, args), args.n_updates)
            if args.profile_dir is not None:
                profile_update(model, f"{args.profile_dir}/{name}_update_profile.txt")
            row = f"{name:<8} {speeds[name]:>14.1f} {bf16:>14.3f} {fp32:>14.3f} {fp32 / bf16:>10.2f}"
        print(row, flush=True)
        model.get_env().close()
    if "ppo" in speeds:
        ratios = [
            f"{name} / ppo env steps per second: {speed / speeds['ppo']:.2f}"
            for name, speed in speeds.items()
            if name != "ppo"
        ]
        print("\n" + "\n".join(ratios))
    print(steal_report(start_ticks))


if __name__ == "__main__":
    main()
