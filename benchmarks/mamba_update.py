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
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch as th
from throughput import cpu_description, profile_update  # benchmarks/ is the script's folder, so it is on sys.path

from sb3_clwpo import MAMBA, make_vec_env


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
        for repeat in range(2):
            timer = PhaseTimer(model) if repeat == 1 else None
            start = time.perf_counter()
            model.train(gradient_steps=1, batch_size=model.batch_size)
            total = time.perf_counter() - start
            print(f"{policy_kwargs or 'defaults'}: one MAMBA update", round(total, 1), "s", flush=True)
            if timer is not None:
                print(timer.report(total), flush=True)
    print(cpu_description(), th.get_num_threads(), "threads")
    print(f"profile of the last variant ({policy_kwargs or 'defaults'}) -> {args.out}")
    profile_update(model, args.out)


if __name__ == "__main__":
    main()
