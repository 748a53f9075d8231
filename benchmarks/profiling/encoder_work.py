"""
CNN encoder work per agent-step of SB3 PPO, MASAC and CLWPO at the experiments' settings: a FLOP count, not a timing.

All three encode each agent's 2 x 64 x 64 frame with the same NatureCNN (``AgentImageCNN``). Its forward and
forward-plus-backward FLOPs per frame are counted with ``torch.utils.flop_counter.FlopCounterMode``; how many times
each algorithm passes an agent-step's frame through it follows from its hyperparameters
(``sb3_clwpo/experiments/hyperparams/<algo>.yml`` over the class defaults, ``gradient_steps`` 1):

- PPO: once forward to act, then ``n_epochs`` times forward and backward;
- MASAC: once to act; each update draws ``batch_size`` team steps and encodes every agent's frame at ``t`` forward
  and backward and at ``t + 1`` forward only, every ``train_freq`` env steps of ``n_envs`` copies;
- CLWPO: once to act; each update encodes ``batch_size`` windows of ``seq_len`` team steps forward and backward
  (one representation pass), every ``train_freq`` env steps of ``n_envs`` copies.

    python benchmarks/profiling/encoder_work.py | tee benchmarks/results/hardware/profiling/encoder_work/flop_counts.txt

It runs the encoder on a handful of frames only, so it may run beside other work.
"""

import inspect
import sys
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from torch.utils.flop_counter import FlopCounterMode

from sb3_clwpo.common.encoders import AgentImageCNN
from sb3_clwpo.experiments.runs.config import resolve_hyperparams, split_hyperparams
from sb3_clwpo.experiments.runs.registry import get_spec

TASKS = ("pistonball_5", "cooperative_pong")


def frame_flops(frames: int = 8) -> tuple[float, float]:
    """Forward and forward-plus-backward FLOPs of the encoder per frame (one agent, uint8 input)."""
    encoder = AgentImageCNN(spaces.Box(0, 255, (2, 64, 64), np.uint8), n_agents=1, features_dim=256)
    obs = th.randint(0, 256, (frames, 1, 2, 64, 64), dtype=th.uint8)
    with FlopCounterMode(display=False) as forward, th.no_grad():
        encoder(obs)
    with FlopCounterMode(display=False) as both:
        encoder(obs).sum().backward()
    return forward.get_total_flops() / frames, both.get_total_flops() / frames


def settings(algo: str, task: str) -> dict[str, Any]:
    """The run's algorithm arguments over its class's defaults, with ``n_envs`` from its env settings."""
    env_kwargs, _, algo_kwargs = split_hyperparams(resolve_hyperparams(algo, task))
    parameters = inspect.signature(get_spec(algo).load_class().__init__).parameters
    defaults = {name: p.default for name, p in parameters.items() if p.default is not p.empty}
    return {**defaults, **algo_kwargs, "n_envs": env_kwargs["n_envs"]}


def passes_per_agent_step(algo: str, task: str) -> tuple[float, float]:
    """``(forward-only passes, forward-and-backward passes)`` of one agent-step's frame."""
    s = settings(algo, task)
    if algo == "ppo":
        return 1.0, float(s["n_epochs"])
    assert s["gradient_steps"] == 1 and isinstance(s["train_freq"], int), s
    agent_steps_per_update = s["train_freq"] * s["n_envs"]  # per agent: all copies step at once
    if algo == "masac":
        rows = s["batch_size"] / agent_steps_per_update
        return 1.0 + rows, rows  # frame t with a graph, frame t + 1 without
    return 1.0, s["batch_size"] * s["seq_len"] / agent_steps_per_update


def main() -> None:
    forward, both = frame_flops()
    print(f"$ python {' '.join(sys.argv)}")
    frame = f"{forward / 1e6:.2f} MFLOP forward, {both / 1e6:.2f} forward+backward"
    print(f"torch {th.__version__}; NatureCNN on a 2 x 64 x 64 frame: {frame}\n")
    print(f"{'task':<17} {'algo':<6} {'fwd passes':>10} {'fwd+bwd passes':>14} {'MFLOP/agent-step':>16} {'x PPO':>6}")
    for task in TASKS:
        ppo = None
        for algo in ("ppo", "masac", "clwpo"):
            fwd, fwd_bwd = passes_per_agent_step(algo, task)
            mflop = (fwd * forward + fwd_bwd * both) / 1e6
            ppo = ppo or mflop
            print(f"{task:<17} {algo:<6} {fwd:>10.1f} {fwd_bwd:>14.1f} {mflop:>16.1f} {mflop / ppo:>6.2f}")


if __name__ == "__main__":
    main()
