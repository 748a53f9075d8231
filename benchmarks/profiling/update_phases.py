"""
Where one CLWPO update spends its wall-clock, phase by phase.

Times each step of ``CLWPO._update`` (the representation pass and CVB, teammate models, critics, actors,
imagination, values) over several updates of a model whose replay buffer holds ``--learning-starts`` random
env steps. Each ``step:`` row is one optimizer step: backward pass, gradient clipping and ``Adam.step``;
with ``critic_representation_weight > 0`` (the default) ``step:train/critic_loss`` also carries the CVB's
backward pass through the encoder, GRU and latent world.

    python benchmarks/profiling/update_phases.py [--task cooperative_pong] [--n-updates 10] [--mixed-precision]

Run it alone on the machine: two processes sharing two cores oversubscribe the kernels' threads and the
times mean nothing.
"""

import argparse
import collections
import time
from collections.abc import Callable
from typing import Any

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import numpy as np
import torch as th
from throughput import cpu_description, cpu_ticks, steal_report, timed

import sb3_clwpo.clwpo.clwpo as clwpo_module
from sb3_clwpo import CLWPO, make_vec_env
from sb3_clwpo.experiments.runs.config import resolve_hyperparams, split_hyperparams

MODULE_FUNCTIONS = (
    "teammate_loss",
    "teammate_errors",
    "soft_next_value",
    "soft_critic_loss",
    "soft_actor_loss",
    "imagination_value_loss",
)
MODEL_METHODS = ("world_model_loss", "_imagine")


def instrument(model: CLWPO, wrap: Callable[[Callable[..., Any], str], Callable[..., Any]]) -> None:
    """Replace each phase of ``model``'s update (``MODULE_FUNCTIONS``, ``MODEL_METHODS``, every optimizer step, labelled
    ``step:<loss>``) with ``wrap(function, label)``."""
    for name in MODULE_FUNCTIONS:
        setattr(clwpo_module, name, wrap(getattr(clwpo_module, name), name))
    for name in MODEL_METHODS:
        setattr(model, name, wrap(getattr(model, name), name))
    step = model._step
    model._step = lambda optimizer, loss, label: wrap(step, f"step:{label}")(optimizer, loss, label)  # type: ignore[method-assign,assignment]


def warm_model(task: str, learning_starts: int, mixed_precision: bool, algo_class: type[Any] = CLWPO) -> Any:
    """CLWPO (or ``algo_class``) with the `cpu` protocol's settings for ``task`` (batch, env pipeline), updates under way."""
    env_kwargs, _, params = split_hyperparams(resolve_hyperparams(algo_class.__name__.lower(), task))
    params.update(learning_starts=learning_starts, mixed_precision=mixed_precision, seed=0)
    model = algo_class(params.pop("policy"), make_vec_env(task, seed=0, **env_kwargs), **params)
    model.learn(learning_starts + 100)  # fills the buffer and runs the first updates (allocations, kernels)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pistonball_5")
    parser.add_argument("--n-updates", type=int, default=10)
    parser.add_argument("--learning-starts", type=int, default=1_000, help="agent-steps of random play before timing")
    parser.add_argument("--mixed-precision", action="store_true", help="bf16 autocast (default: fp32)")
    args = parser.parse_args()
    start_ticks = cpu_ticks()

    model = warm_model(args.task, args.learning_starts, args.mixed_precision)

    totals: dict[str, float] = collections.defaultdict(float)
    instrument(model, lambda function, label: timed(function, totals, label))
    times = []
    for _ in range(args.n_updates):
        start = time.perf_counter()
        model.train(gradient_steps=1, batch_size=model.batch_size)
        times.append(time.perf_counter() - start)
    total = sum(times)
    totals["rest (sampling, logging, targets)"] = total - sum(totals.values())

    print(f"CLWPO update on {args.task}, batch {model.batch_size} x seq_len {model.seq_len}, {model.n_agents} agents,")
    precision = "bf16" if model.use_mixed_precision else "fp32"
    print(f"{precision}, {th.get_num_threads()} torch threads, torch {th.__version__}, {cpu_description()}")
    print(f"median {np.median(times):.3f} s per update over {args.n_updates}\n")
    print(f"{'phase':<40} {'ms/update':>10} {'share':>7}")
    for label, seconds in sorted(totals.items(), key=lambda item: -item[1]):
        print(f"{label:<40} {seconds / args.n_updates * 1000:>10.1f} {seconds / total:>7.1%}")
    print(steal_report(start_ticks))


if __name__ == "__main__":
    main()
