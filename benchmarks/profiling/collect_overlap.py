"""
Whether collecting env steps while CLWPO updates pays on this machine's cores.

``learn`` alternates ``train_freq`` env steps of the copies (an action from ``predict``, then ``env.step``) with one
update, on one process. An actor-learner split would run the two at once, the actor one update behind. This times one
such round, ``--train-freq`` env steps and one update of the `cpu` protocol's pistonball_5 model, four ways, the ways
alternating over ``--rounds`` rounds:

- ``sequential``: as ``learn`` runs them;
- ``thread``: the update in a Python thread while the main thread collects with a copy of the policy, both on the
  process's ``torch`` threads (2 on a 2-core machine);
- ``thread, 1 torch thread``: the same with one intra-op thread, so that the two Python threads do not share a pool;
- ``process``: a spawned process (one ``torch`` thread, its own model and env copies) collects the round's steps
  while this one updates, each round started and awaited through a pipe. No weights travel, so this is the best case
  of the split.

Only the wall-clock is measured: the copies' rewards, and whether a one-update lag changes learning, are not.

    python benchmarks/profiling/collect_overlap.py | tee -a benchmarks/results/hardware/profiling/collect_overlap/<cpu>.txt

Run it alone on the machine.
"""

import argparse
import copy
import multiprocessing
import statistics
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import numpy as np
import torch as th
from throughput import cpu_description, cpu_ticks, steal_report
from update_phases import warm_model

TASK = "pistonball_5"


class Collector:
    """Steps ``model``'s env copies with a copy of its policy, carrying the recurrent state between calls."""

    def __init__(self, model: Any) -> None:
        self.env, self.policy = model.env, copy.deepcopy(model.policy)
        self.obs, self.state = model._last_obs, None
        self.starts = np.zeros(self.env.num_envs, dtype=bool)

    def __call__(self, steps: int) -> None:
        for _ in range(steps):
            actions, self.state = self.policy.predict(self.obs, self.state, self.starts, deterministic=False)
            self.obs, _, self.starts, _ = self.env.step(actions)


def collector_process(connection: Connection, learning_starts: int, mixed_precision: bool) -> None:
    """Child: build a model like the parent's, then collect the steps each message asks for and answer."""
    th.set_num_threads(1)
    collect = Collector(warm_model(TASK, learning_starts, mixed_precision))
    connection.send("ready")
    while (steps := connection.recv()) is not None:
        collect(steps)
        connection.send("done")


def round_time(run: Callable[[], None]) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train-freq", type=int, default=4, help="env steps of the copies per update (the default's)")
    parser.add_argument("--learning-starts", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=4, help="rounds of the four ways, alternating")
    parser.add_argument("--repeats", type=int, default=5, help="timed collect-and-update rounds per way and round")
    parser.add_argument("--no-mixed-precision", action="store_true", help="fp32 instead of bf16 autocast")
    args = parser.parse_args()
    ticks = cpu_ticks()
    mixed_precision, steps = not args.no_mixed_precision, args.train_freq
    model = warm_model(TASK, args.learning_starts, mixed_precision)
    collect = Collector(model)
    threads = th.get_num_threads()

    def update() -> None:
        model.train(gradient_steps=1, batch_size=model.batch_size)

    def sequential() -> None:
        collect(steps)
        update()

    def threaded() -> None:
        learner = threading.Thread(target=update)
        learner.start()
        collect(steps)
        learner.join()

    def one_thread() -> None:
        th.set_num_threads(1)
        try:
            threaded()
        finally:
            th.set_num_threads(threads)

    context = multiprocessing.get_context("spawn")
    parent, child = context.Pipe()
    worker = context.Process(target=collector_process, args=(child, args.learning_starts, mixed_precision))
    worker.start()
    assert parent.recv() == "ready"

    def in_process() -> None:
        parent.send(steps)
        update()
        assert parent.recv() == "done"

    ways: dict[str, Callable[[], None]] = {
        "sequential": sequential,
        "thread": threaded,
        "thread, 1 torch thread": one_thread,
        "process": in_process,
    }
    collect_times, update_times = [], []
    times: dict[str, list[float]] = {name: [] for name in ways}
    try:
        for _ in range(args.rounds):
            for _ in range(args.repeats):
                collect_times.append(round_time(lambda: collect(steps)))
                update_times.append(round_time(update))
            for name, run in ways.items():
                run()  # the way's first round after a switch (thread pools, pipes) is not timed
                times[name] += [round_time(run) for _ in range(args.repeats)]
    finally:
        parent.send(None)
        worker.join()

    precision = "bf16 autocast" if mixed_precision else "fp32"
    command = "python benchmarks/profiling/collect_overlap.py"
    print(f"$ {command} --train-freq {steps} --rounds {args.rounds} --repeats {args.repeats}")
    print(f"machine: {cpu_description()}, {threads} torch threads, torch {th.__version__}, {precision}")
    copies = model.n_envs // model.n_agents
    print(f"task {TASK}, {copies} copies x {model.n_agents} agents, {steps} env steps of the copies and one update per round")
    print(f"alone: {steps} env steps {statistics.median(collect_times) * 1e3:.1f} ms, "
          f"one update {statistics.median(update_times) * 1e3:.1f} ms (medians)")  # fmt: skip
    reference = statistics.median(times["sequential"])
    print(f"{'way':<24}  {'ms/round':>8}  {'x sequential speed':>18}")
    for name, values in times.items():
        median = statistics.median(values)
        print(f"{name:<24}  {median * 1e3:8.1f}  {reference / median:18.2f}")
    print(steal_report(ticks))


if __name__ == "__main__":
    main()
