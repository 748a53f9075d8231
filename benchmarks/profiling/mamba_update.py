"""
How long one MAMBA update takes, and where it spends the time (torch profiler).

``benchmarks/throughput.py`` times MAMBA inside ``learn``, which at a couple of minutes per update on a 2-core CPU
does not finish in useful time; this script fills the replay buffer with random play instead, times updates of each
variant on the same buffer contents (same seed, same run) and profiles the last variant's. Variants: ``reference``
(MAMBA's defaults, the reference's sizes), ``yml`` (the experiments' pistonball_5 settings, ``hyperparams/mamba.yml``)
and ``reference_shared`` / ``yml_shared`` (the same with one set of weights for all agents); ``--set KEY:VALUE``
(as ``train --hyperparams``) overrides a MAMBA argument in every variant, to size a configuration before writing it down.

    python benchmarks/profiling/mamba_update.py [--variants reference yml] [--set batch_size:8 seq_len:20]
        [--out benchmarks/results/hardware/profiling/mamba_update/avx2_reference_sizes.txt]
"""

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import torch as th
from throughput import TASK, cpu_description, profile_update

from sb3_clwpo import MAMBA, make_vec_env
from sb3_clwpo.experiments.runs.config import parse_overrides, read_hyperparams, split_hyperparams


class PhaseTimer:
    """Seconds spent in the update's phases, by wrapping the model's own methods (no copy of the update's code)."""

    def __init__(self, model: MAMBA) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._depth = 0  # only the outermost phase counts (imagination calls the actor and the critic too)
        self._wrap(model, "world_model_loss", lambda *_: "world model forward")
        self._wrap(model, "imagine", lambda *_: "imagination (no gradient)")
        # The optimizer steps, by the loss they take (each includes its backward pass).
        self._wrap(model, "_clipped_step", lambda *args: {"world_model/total": "world model backward + step",
                                                          "train/actor_loss": "actor backward + step",
                                                          "train/value_loss": "critic backward + step"}[args[3]])  # fmt: skip
        self._wrap(model.policy, "actor_logits", lambda *_: "actor forward (PPO)")
        self._wrap(model.policy, "values", lambda *_: "critic forward (PPO)")

    def _wrap(self, owner: object, name: str, phase: Callable[..., str]) -> None:
        method = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            self._depth += 1
            try:
                return method(*args, **kwargs)
            finally:
                self._depth -= 1
                if self._depth == 0:
                    self.seconds[phase(*args)] += time.perf_counter() - start

        setattr(owner, name, timed)

    def report(self, total: float) -> str:
        rows = [f"  {phase:<28} {seconds:7.1f} s {100 * seconds / total:5.1f}%" for phase, seconds in self.seconds.items()]
        rest = total - sum(self.seconds.values())
        return "\n".join([*rows, f"  {'other':<28} {rest:7.1f} s {100 * rest / total:5.1f}%"])


def variant_kwargs(name: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """MAMBA's keyword arguments of a variant (see the module docstring), ``overrides`` applied last."""
    base, _, shared = name.partition("_")
    if base not in ("reference", "yml") or shared not in ("", "shared"):
        raise ValueError(f"Unknown variant {name!r}: use reference, yml, reference_shared or yml_shared.")
    kwargs: dict[str, Any] = {"policy": "CnnPolicy"}
    if base == "yml":
        kwargs.update(split_hyperparams(read_hyperparams("mamba", TASK))[2])
    kwargs.update(overrides)
    if shared:
        kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}), "share_agent_params": True}
    # learning_starts out of reach: learn() only plays randomly, so every variant stores the same transitions.
    return {**kwargs, "learning_starts": 10**9}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/results/hardware/profiling/mamba_update/avx2_reference_sizes.txt")
    parser.add_argument("--variants", nargs="+", default=["reference"], help="reference, yml, *_shared")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY:VALUE", help="MAMBA arguments, as train --hyperparams")
    parser.add_argument("--repeats", type=int, default=2, help="timed updates per variant (the last one by phase)")
    args = parser.parse_args()
    overrides = parse_overrides(args.set)

    for name in args.variants:
        kwargs = variant_kwargs(name, overrides)
        # The yml's image pipeline (hyperparams/mamba.yml: one frame, the GRU carries the history).
        env = make_vec_env(TASK, n_envs=4, seed=0, frame_stack=1, image_size=64, max_cycles=125)
        model = MAMBA(env=env, seed=0, **kwargs)
        sizes = ("batch_size", "seq_len", "horizon", "ppo_epochs", "ppo_batch_size", "imagination_batch_size")
        print(f"{name}: { {key: getattr(model, key) for key in sizes} }, share={model.policy.share_agent_params}")
        start = time.perf_counter()
        model.learn(2600)  # a little more than one 125-step episode of each copy
        print(f"{name}: collect 2600 agent-steps (random)", round(time.perf_counter() - start, 1), "s")
        for repeat in range(args.repeats):
            timer = PhaseTimer(model) if repeat == args.repeats - 1 else None
            start = time.perf_counter()
            model.train(gradient_steps=1, batch_size=model.batch_size)
            total = time.perf_counter() - start
            print(f"{name}: one MAMBA update", round(total, 2), "s", flush=True)
            if timer is not None:
                print(timer.report(total), flush=True)
    print(cpu_description(), th.get_num_threads(), "threads")
    print(f"profile of the last variant ({name}) -> {args.out}")
    profile_update(model, args.out)


if __name__ == "__main__":
    main()
