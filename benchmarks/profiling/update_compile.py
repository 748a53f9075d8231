"""
What ``torch.compile`` (inductor, CPU) saves on one CLWPO update, against the eager update on the same model.

About a third of an update is a fixed cost of its ~8,500 dispatched ops (``update_batch.py``), which fusing the
element-wise ops of a traced graph would cut. One ``--target`` per run is compiled, forward and backward:

- ``local_step``: the representation's GRU-and-MLP step (Eq. 6, f2-f3), which ``observe`` calls once per time step;
- ``observe``: the whole representation pass (encoder and the GRU loop over the window);
- ``losses``: ``observe`` and the update's loss functions: ``cvb_loss`` (Eq. 7), ``soft_next_value``,
  ``soft_critic_loss`` and ``soft_actor_loss`` (Eq. 2-4), ``teammate_loss`` and ``teammate_errors`` (Eq. 8-10),
  ``imagination_value_loss`` (Eq. 12).

The imagination rollout is left eager: its adaptive length (Eq. 10) changes the traced loop between updates.
Prints the time of the first updates with the compiled target (tracing, compiling, and the updates), then eager and
compiled updates in alternating rounds. Inductor caches what it compiled on disk, so the first time depends on that
cache: run with an empty one (below) for what a first ``learn`` pays.

    for target in local_step observe losses; do
        TORCHINDUCTOR_CACHE_DIR=$(mktemp -d) python benchmarks/profiling/update_compile.py --target $target
    done | tee benchmarks/results/hardware/profiling/update_compile/avx512bf16.txt

Run it alone on the machine.
"""

import argparse
import statistics
from collections.abc import Callable
from typing import Any

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import torch as th
from throughput import (
    cpu_description,
    cpu_ticks,
    steal_report,
    update_times,
)
from update_phases import MODULE_FUNCTIONS, warm_model

import sb3_clwpo.clwpo.clwpo as clwpo_module
from sb3_clwpo import CLWPO

LOSSES = ("cvb_loss", *MODULE_FUNCTIONS)


def swaps(model: CLWPO, target: str) -> dict[tuple[Any, str], tuple[Callable[..., Any], Callable[..., Any]]]:
    """``(owner, name) -> (eager, compiled)`` for what ``target`` compiles."""
    representation = model.policy.representation
    names = {"local_step": ["local_step"], "observe": ["observe"], "losses": ["observe"]}[target]
    pairs: dict[tuple[Any, str], tuple[Callable[..., Any], Callable[..., Any]]] = {}
    for name in names:
        eager = getattr(representation, name)
        pairs[(representation, name)] = (eager, th.compile(eager))
    if target == "losses":
        for name in LOSSES:
            eager = getattr(clwpo_module, name)
            pairs[(clwpo_module, name)] = (eager, th.compile(eager))
    return pairs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target", choices=("local_step", "observe", "losses"), default="losses")
    parser.add_argument("--task", default="pistonball_5")
    parser.add_argument("--learning-starts", type=int, default=400)
    parser.add_argument("--first-updates", type=int, default=3, help="updates in the first, compiling, time")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=8, help="timed updates per setting and round")
    parser.add_argument("--no-mixed-precision", action="store_true", help="fp32 instead of bf16 autocast")
    args = parser.parse_args()
    ticks = cpu_ticks()
    th.manual_seed(0)
    model = warm_model(args.task, args.learning_starts, not args.no_mixed_precision)
    pairs = swaps(model, args.target)

    def use(compiled: bool) -> None:
        for (owner, name), functions in pairs.items():
            setattr(owner, name, functions[compiled])

    use(True)
    first = sum(update_times(model, args.first_updates))
    precision = "fp32" if args.no_mixed_precision else "bf16 autocast"
    print(f"$ python benchmarks/profiling/update_compile.py --target {args.target} --task {args.task}")
    print(f"machine: {cpu_description()}, {th.get_num_threads()} torch threads, torch {th.__version__}, {precision}")
    print(f"first {args.first_updates} updates with {args.target} compiled (tracing and compiling included): {first:.1f} s")
    print(f"{'round':>5}  {'eager ms':>8}  {'compiled ms':>11}  {'eager / compiled':>16}")
    ratios = []
    for index in range(args.rounds):
        use(False)
        eager = statistics.median(update_times(model, args.repeats))
        use(True)
        compiled = statistics.median(update_times(model, args.repeats))
        ratios.append(eager / compiled)
        print(f"{index:5d}  {eager * 1e3:8.1f}  {compiled * 1e3:11.1f}  {ratios[-1]:16.2f}")
    print(f"median eager / compiled: {statistics.median(ratios):.2f}")
    print(steal_report(ticks))


if __name__ == "__main__":
    main()
