"""
How one CLWPO update's time grows with its batch of windows, and how many tensor ops it dispatches, phase by phase.

1. The median time of ``train(gradient_steps=1, batch_size=b)`` for each ``b`` of ``--batches``, imagination from
   ``max(64, 4 b)`` states (the default's 64 at 16 windows, the same share of the windows' states above), the sizes
   alternating over ``--repeats`` rounds on one model and replay buffer. The time per window shows what fewer, larger
   updates at the same replay ratio would save; the time at one window is the update's fixed cost.
2. The aten ops that one update at 16 windows dispatches (``TorchDispatchMode``, backward passes included), per phase
   of ``CLWPO._update`` (the functions that ``update_phases.py`` times, plus ``observe``, the GRU loop): a per-op
   overhead of a few microseconds makes thousands of small ops a cost that no batch size amortises.

    python benchmarks/profiling/update_batch.py --mixed-precision \\
        | tee benchmarks/results/hardware/profiling/update_batch/avx512bf16.txt

Run it alone on the machine.
"""

import argparse
import collections
import functools
from collections.abc import Callable
from typing import Any

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import numpy as np
from throughput import (
    cpu_description,
    cpu_ticks,
    steal_report,
    update_times,
)
from torch.utils._python_dispatch import TorchDispatchMode
from update_phases import instrument, warm_model

import sb3_clwpo.clwpo.clwpo as clwpo_module
from sb3_clwpo import CLWPO


def imagination_starts(batch: int) -> int:
    return max(64, 4 * batch)


def time_batches(model: CLWPO, batches: list[int], repeats: int) -> None:
    times: dict[int, list[float]] = collections.defaultdict(list)
    for _ in range(repeats):
        for batch in batches:
            model.imagination_batch_size = imagination_starts(batch)
            model.train(gradient_steps=1, batch_size=batch)  # this size's kernels and allocations
            times[batch] += update_times(model, 3, batch)
    reference = float(np.median(times[16])) if 16 in times else None
    print(f"{'windows':>7}  {'imagined starts':>15}  {'ms/update':>9}  {'ms/window':>9}  {'x time at 16':>12}")
    for batch in batches:
        median = float(np.median(times[batch]))
        ratio = f"{median / reference:12.2f}" if reference else f"{'-':>12}"
        print(f"{batch:7d}  {imagination_starts(batch):15d}  {median * 1e3:9.1f}  {median / batch * 1e3:9.1f}  {ratio}")


class OpCounter(TorchDispatchMode):
    """Counts the aten ops dispatched under it, by the phase that ``phase[0]`` names."""

    def __init__(self) -> None:
        super().__init__()
        self.phase = ["rest (sampling, targets, logging)"]
        self.counts: collections.Counter[str] = collections.Counter()
        self.ops: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)

    def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        self.counts[self.phase[0]] += 1
        self.ops[self.phase[0]][str(func.overloadpacket)] += 1
        return func(*args, **(kwargs or {}))

    def labelled(self, function: Callable[..., Any], label: str) -> Callable[..., Any]:
        @functools.wraps(function)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            outer, self.phase[0] = self.phase[0], label
            try:
                return function(*args, **kwargs)
            finally:
                self.phase[0] = outer

        return wrapper


def count_ops(model: CLWPO) -> None:
    counter = OpCounter()
    instrument(model, counter.labelled)
    # Two phases inside world_model_loss, which update_phases.py times as one.
    clwpo_module.cvb_loss = counter.labelled(clwpo_module.cvb_loss, "cvb_loss")  # type: ignore[assignment]
    representation = model.policy.representation
    representation.observe = counter.labelled(representation.observe, "observe (encoder and GRU loop)")  # type: ignore[method-assign]
    model.imagination_batch_size = imagination_starts(16)
    with counter:
        model.train(gradient_steps=1, batch_size=16)
    total = sum(counter.counts.values())
    print(f"\naten ops dispatched by one update of 16 windows: {total}")
    print(f"{'phase':40s} {'ops':>6} {'share':>6}  most frequent")
    for phase, count in counter.counts.most_common():
        frequent = ", ".join(f"{op.removeprefix('aten.')} {n}" for op, n in counter.ops[phase].most_common(4))
        print(f"{phase:40s} {count:6d} {count / total:6.1%}  {frequent}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pistonball_5")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16, 32, 64])
    parser.add_argument("--repeats", type=int, default=3, help="rounds over the batch sizes, 3 updates each")
    parser.add_argument("--learning-starts", type=int, default=1_000, help="agent-steps of random play before timing")
    parser.add_argument("--mixed-precision", action="store_true", help="bf16 autocast (default: fp32)")
    args = parser.parse_args()
    start_ticks = cpu_ticks()
    model = warm_model(args.task, args.learning_starts, args.mixed_precision)
    precision = "bf16 autocast" if args.mixed_precision else "fp32"
    print(f"CLWPO updates on {args.task}, windows of {model.seq_len} steps, {precision}, {cpu_description()}")
    time_batches(model, args.batches, args.repeats)
    count_ops(model)
    print(steal_report(start_ticks))


if __name__ == "__main__":
    main()
