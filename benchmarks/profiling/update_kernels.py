"""
Kernel choices of the update on CPU, each against what it replaced, then the whole update before and after.

1. Convolutions: ``_AgentConvEncoder`` runs per-agent weights either as one grouped ``conv2d`` (agents on the
   channel axis) or as a loop over agents, each a plain ``channels_last`` convolution with its own block of the
   same weights; it picks the loop for batches of at least ``encoders.PER_AGENT_CONV_MIN_BATCH`` frames per agent.
   Timed on the NatureCNN encoder (64x64, 2 stacked frames) at acting and training batch sizes; with ``--bf16``
   (CPUs with native bf16 only) under bf16 autocast with ``channels_last`` weights, as mixed precision runs it (the
   loop from ``encoders.PER_AGENT_CONV_MIN_BATCH_BF16`` frames per agent there).
2. Adam: PyTorch's default CPU implementation (a Python loop over tensors) against ``fused=True``, which the
   package's policies now default to (``fused_optimizer_kwargs``), on CLWPO's five optimizers.
3. One CLWPO update of the `cpu` protocol on each task, before (grouped, unfused) and after (both changes), the two
   alternating on the same model and replay buffer; with ``--bf16`` under bf16 autocast, before (grouped) and after
   (the loop from ``PER_AGENT_CONV_MIN_BATCH_BF16`` frames), fused Adam in both.
4. MASAC's encoder pass over its (B, 2) windows: both rows in one pass with a graph (before) against row 0 with a
   graph and row 1 (the next observation, whose features are detached) without one (after), forward and backward.
5. One MASAC update of the `cpu` protocol on pistonball_5 with the checked-out code (run it at two commits to
   compare them); with ``--bf16`` under bf16 autocast, grouped convolutions against the package's choice, alternating.
6. ``channels_last`` inputs against the default layout for the convolutions that all agents share: a shared-weight
   encoder's (``share_agent_params``, agents folded into the batch) and the pixel decoder's transposed ones
   (``ObservationDecoder``: MAMBA, CLWPO-rec_obs), forward and backward.
7. The encoders' input frames: a channels_last copy of each agent's uint8 frames, then a float32 product that
   autocast casts again (before), against a cast straight to the convolutions' dtype, scaled there, then
   channels_last (after); one CLWPO update per task and one MASAC update on pistonball_5, alternating, in fp32 and
   (CPUs with native bf16) under bf16 autocast.
8. The NatureCNN encoder's three convolutions one by one, on one agent's 256 frames (a training batch's share), in
   fp32 and (CPUs with native bf16) under bf16 autocast, ``channels_last`` as the package runs them: the forward
   pass, and the backward pass for the input's gradient, the weight's, and both (the input's and the weight's
   gradient each take the forward pass's multiply-adds, so both at the forward pass's speed would be 2x its time).
   The first layer's input gradient is never computed in an update (the frames need none). Under bf16, the weight
   gradient is also timed in fp32 from the same bf16 values (``convolution_backward`` on fp32 copies, casts included).

    python benchmarks/profiling/update_kernels.py | tee benchmarks/results/hardware/profiling/update_kernels/avx2.txt
    python benchmarks/profiling/update_kernels.py --sections convs clwpo_update masac_update --bf16 \\
        | tee benchmarks/results/hardware/profiling/update_kernels/avx512bf16.txt
    python benchmarks/profiling/update_kernels.py --sections conv_layers \\
        | tee benchmarks/results/hardware/profiling/update_kernels/avx512bf16_conv_layers.txt

Run it alone on the machine.
"""

import argparse
import functools
import sys
import time
from collections.abc import Callable

import _benchmarks_path  # noqa: F401  (benchmarks/ on sys.path, for throughput)
import numpy as np
import torch as th
from gymnasium import spaces
from throughput import cpu_description, cpu_ticks, steal_report
from torch import nn
from update_phases import warm_model

from sb3_clwpo import CLWPO, MASAC, make_vec_env
from sb3_clwpo.clwpo.world_model import ObservationDecoder
from sb3_clwpo.common import encoders
from sb3_clwpo.common.encoders import AgentImageCNN, _AgentConvEncoder
from sb3_clwpo.common.layers import AgentConv2d
from sb3_clwpo.common.precision import autocast, bf16_supported

GROUPED = 10**9  # a PER_AGENT_CONV_MIN_BATCH that no batch reaches: always the grouped call
# The package's thresholds (fp32, bf16 autocast), restored after each section.
DEFAULTS = (encoders.PER_AGENT_CONV_MIN_BATCH, encoders.PER_AGENT_CONV_MIN_BATCH_BF16)


def set_thresholds(fp32: int, bf16: int) -> None:
    encoders.PER_AGENT_CONV_MIN_BATCH, encoders.PER_AGENT_CONV_MIN_BATCH_BF16 = fp32, bf16


def median_ms(function: Callable[[], object], repeats: int) -> float:
    function()  # warm-up (oneDNN picks its kernels on the first call of a shape)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1000


def time_encoder(n_agents: int, batch: int, threshold: int, backward: bool, repeats: int, bf16: bool = False) -> float:
    th.manual_seed(0)
    encoder = AgentImageCNN(spaces.Box(0, 255, (2, 64, 64), np.uint8), n_agents)
    if bf16:
        encoder.to(memory_format=th.channels_last)  # type: ignore[call-overload]  # as CLWPOPolicy does under bf16
    obs = th.randint(0, 256, (batch, n_agents, 2, 64, 64), dtype=th.uint8)
    set_thresholds(threshold, threshold)

    def step() -> None:
        with autocast(th.device("cpu"), bf16):
            if backward:
                encoder(obs).float().square().mean().backward()
            else:
                with th.no_grad():
                    encoder(obs)

    return median_ms(step, repeats)


def clwpo_optimizers(model: CLWPO) -> list[th.optim.Optimizer]:
    policy = model.policy
    names = ("world_model", "teammate", "critic", "actor", "value")
    return [getattr(policy, f"{name}_optimizer") for name in names]


def time_adam(kwargs: dict[str, bool]) -> float:
    """Milliseconds of one step of each of CLWPO's optimizers with ``kwargs``, on copies of its parameters."""
    model = CLWPO("CnnPolicy", make_vec_env("pistonball_5", n_envs=1, seed=0), seed=0, mixed_precision=False)
    total = 0.0
    for optimizer in clwpo_optimizers(model):
        params = [th.nn.Parameter(p.detach().clone()) for group in optimizer.param_groups for p in group["params"]]
        for param in params:
            param.grad = th.randn_like(param)
        copy = th.optim.Adam(params, lr=3e-4, foreach=kwargs.get("foreach"), fused=kwargs.get("fused"))
        total += median_ms(copy.step, repeats=10)
    model.get_env().close()
    return total


def time_masac_encoder(batch: int, repeats: int) -> dict[str, float]:
    """Milliseconds of MASAC's encoder forward and backward on ``(batch, 2)`` windows of pistonball_5, both ways."""
    th.manual_seed(0)
    encoder = AgentImageCNN(spaces.Box(0, 255, (2, 64, 64), np.uint8), 5)
    obs = th.randint(0, 256, (batch, 2, 5, 2, 64, 64), dtype=th.uint8)

    def one_pass() -> None:
        encoder(obs)[:, 0].square().mean().backward()

    def row_zero_only() -> None:
        features = encoder(obs[:, 0])
        with th.no_grad():
            encoder(obs[:, 1])
        features.square().mean().backward()

    return {"both rows with a graph": median_ms(one_pass, repeats), "row 1 without": median_ms(row_zero_only, repeats)}


def convs_section(batches: list[int], bf16: bool) -> None:
    if bf16 and not bf16_supported(th.device("cpu")):
        print("bf16: this CPU has no native bf16, nothing to time")
        return
    if bf16:
        print("under bf16 autocast, channels_last weights:")
    print(f"{'agents':>6} {'frames':>6} {'pass':<13} {'grouped ms':>11} {'per-agent ms':>13} {'ratio':>6}")
    try:
        for n_agents in (2, 5):
            for batch in batches:
                for backward in (False, True):
                    grouped = time_encoder(n_agents, batch, GROUPED, backward, repeats=9, bf16=bf16)
                    looped = time_encoder(n_agents, batch, 1, backward, repeats=9, bf16=bf16)
                    label = "fwd+bwd" if backward else "fwd no_grad"
                    row = f"{n_agents:>6} {batch:>6} {label:<13} {grouped:>11.2f} {looped:>13.2f} {looped / grouped:>6.2f}"
                    print(row, flush=True)
    finally:
        set_thresholds(*DEFAULTS)


def adam_section() -> None:
    print("One step of each of CLWPO's five optimizers (pistonball_5, fp32), median of 10:")
    for name, kwargs in (("for-loop (PyTorch's CPU default)", {"foreach": False}), ("fused", {"fused": True})):
        print(f"  {name:<34} {time_adam(kwargs):>7.1f} ms", flush=True)


def alternate_updates(model: CLWPO | MASAC, before: Callable[[], None], after: Callable[[], None], n_updates: int) -> str:
    """Median seconds of ``model``'s update with the settings ``before`` and ``after`` make, alternating: a table row."""
    seconds: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(n_updates):
        for is_after, times in seconds.items():
            (after if is_after else before)()
            start = time.perf_counter()
            model.train(gradient_steps=1, batch_size=model.batch_size)
            times.append(time.perf_counter() - start)
    set_thresholds(*DEFAULTS)
    old, new = (float(np.median(seconds[key])) for key in (False, True))
    return f"{old:>9.3f} {new:>8.3f} {new / old:>6.2f}"


def kernel_setting(optimizers: list[th.optim.Optimizer], bf16: bool, after: bool) -> None:
    """
    The kernels before or after: under bf16 the convolutions' choice only (fused Adam in both, ``optimizers``
    unused), in fp32 the convolutions' choice and fused Adam for ``optimizers``.
    """
    if bf16:
        set_thresholds(DEFAULTS[0], DEFAULTS[1] if after else GROUPED)
        return
    set_thresholds(DEFAULTS[0] if after else GROUPED, DEFAULTS[1])
    for optimizer in optimizers:
        for group in optimizer.param_groups:
            group["fused"], group["foreach"] = after, False


def clwpo_update_section(tasks: list[str], n_updates: int, bf16: bool) -> None:
    if bf16 and not bf16_supported(th.device("cpu")):
        print("bf16: this CPU has no native bf16, nothing to time")
        return
    precision = "bf16 autocast: grouped convolutions before" if bf16 else "fp32"
    print(f"One CLWPO update (`cpu` protocol settings, {precision}), median of {n_updates} each, before and after")
    print(f"alternating on the same model and replay buffer:\n{'task':<18} {'before s':>9} {'after s':>8} {'ratio':>6}")
    for task in tasks:
        model = warm_model(task, learning_starts=800, mixed_precision=bf16)
        optimizers = [*clwpo_optimizers(model), model.ent_coef_optimizer]

        before, after = (functools.partial(kernel_setting, optimizers, bf16, is_after) for is_after in (False, True))
        row = alternate_updates(model, before, after, n_updates)
        print(f"{task:<18} {row}", flush=True)
        model.get_env().close()


def masac_section() -> None:
    print("MASAC's encoder forward and backward on 128 windows of 2 rows x 5 agents (pistonball_5), median of 9:")
    for name, ms in time_masac_encoder(128, repeats=9).items():
        print(f"  {name:<24} {ms:>7.1f} ms", flush=True)


def masac_update_section(n_updates: int, bf16: bool) -> None:
    model = warm_model("pistonball_5", learning_starts=800, mixed_precision=bf16, algo_class=MASAC)
    if bf16:
        print(f"One MASAC update (`cpu` protocol settings, pistonball_5, bf16 autocast), median of {n_updates} each,")
        print(
            f"grouped convolutions (before) and the package's choice (after), alternating:\n{'':<18} {'before s':>9} "
            f"{'after s':>8} {'ratio':>6}"
        )
        before, after = (functools.partial(kernel_setting, [], True, is_after) for is_after in (False, True))
        row = alternate_updates(model, before, after, n_updates)
        print(f"{'pistonball_5':<18} {row}", flush=True)
    else:
        seconds = median_ms(lambda: model.train(gradient_steps=1, batch_size=model.batch_size), n_updates) / 1000
        print(f"One MASAC update (`cpu` protocol settings, pistonball_5), median of {n_updates}: {seconds:.3f} s")
    model.get_env().close()


def channels_last_section() -> None:
    print("channels_last input against the default layout, forward and backward, median of 7:")
    print(f"{'module':<44} {'default ms':>11} {'channels_last ms':>17} {'ratio':>6}")
    cases: list[tuple[str, nn.Module, th.Tensor]] = []
    for n_agents, batch in ((5, 4), (5, 64), (5, 256), (2, 256)):
        encoder = AgentImageCNN(spaces.Box(0, 255, (2, 64, 64), np.uint8), n_agents, shared=True)
        label = f"shared encoder convs, {n_agents} agents x {batch} frames"
        cases.append((label, encoder.convs, th.rand(batch * n_agents, 2, 64, 64)))
    decoder = ObservationDecoder(spaces.Box(0, 255, (1, 64, 64), np.uint8), 5, 256, 256)
    cases.append(("decoder deconvs, 160 windows x 5 agents", decoder.deconv, th.randn(800, 64, 4, 4)))
    for label, module, x in cases:
        times = []
        for memory_format in (th.contiguous_format, th.channels_last):
            inputs = x.contiguous(memory_format=memory_format)
            times.append(median_ms(lambda: module(inputs).square().mean().backward(), repeats=7))  # noqa: B023
        print(f"{label:<44} {times[0]:>11.1f} {times[1]:>17.1f} {times[1] / times[0]:>6.2f}", flush=True)


def _scaled_before(self: _AgentConvEncoder, obs: th.Tensor) -> th.Tensor:
    return (obs * self.scale).float()


def _agent_conv_features_before(self: _AgentConvEncoder, obs: th.Tensor, agent: int) -> th.Tensor:
    x = self._scaled(obs.contiguous(memory_format=th.channels_last))
    for module in self.convs:
        x = module.agent_forward(x, agent) if isinstance(module, AgentConv2d) else module(x)
    return x.flatten(1)


FRAMES_AFTER = (_AgentConvEncoder._scaled, _AgentConvEncoder._agent_conv_features)


def frames_setting(after: bool) -> None:
    """The encoders' input path before (section 7's docstring) or after, on the class, for every model."""
    scaled, agent_conv_features = FRAMES_AFTER if after else (_scaled_before, _agent_conv_features_before)
    _AgentConvEncoder._scaled, _AgentConvEncoder._agent_conv_features = scaled, agent_conv_features  # type: ignore[method-assign]


def frames_section(tasks: list[str], n_updates: int) -> None:
    precisions = [False, True] if bf16_supported(th.device("cpu")) else [False]
    print(f"One update before and after the input frames' change, median of {n_updates} each, alternating:")
    print(f"{'update':<32} {'before s':>9} {'after s':>8} {'ratio':>6}")
    before, after = (functools.partial(frames_setting, is_after) for is_after in (False, True))
    for bf16 in precisions:
        cases = [(CLWPO, task) for task in tasks] + [(MASAC, "pistonball_5")]
        for algo_class, task in cases:
            model = warm_model(task, learning_starts=800, mixed_precision=bf16, algo_class=algo_class)
            row = alternate_updates(model, before, after, n_updates)
            frames_setting(True)
            label = f"{algo_class.__name__} {task} {'bf16' if bf16 else 'fp32'}"
            print(f"{label:<32} {row}", flush=True)
            model.get_env().close()


def weight_grad_in_fp32(x: th.Tensor, weight: th.Tensor, layer: AgentConv2d, repeats: int) -> float:
    """ms of the bf16 pass's weight (and bias) gradient taken in fp32 from fp32 copies of its bf16 values."""
    x16, weight16 = x.to(th.bfloat16), weight.to(th.bfloat16)
    grad16 = th.ones_like(nn.functional.conv2d(x16, weight16, None, layer.stride))
    sizes = [weight.shape[0]], list(layer.stride), list(layer.padding), list(layer.dilation)

    def run() -> None:
        th.ops.aten.convolution_backward(grad16.float(), x16.float(), weight, *sizes, False, [0, 0], 1, [False, True, True])

    return median_ms(run, repeats)


def conv_pass_ms(
    x: th.Tensor, weight: th.Tensor, layer: AgentConv2d, bf16: bool, grads: tuple[bool, bool], repeats: int
) -> float:
    """ms of ``layer``'s convolution forward, then backward for the input's and / or the weight's gradient (``grads``)."""
    inputs, weights = x.detach().requires_grad_(grads[0]), weight.detach().requires_grad_(grads[1])

    def run() -> None:
        with autocast(th.device("cpu"), bf16):
            out = nn.functional.conv2d(inputs, weights, layer.bias.detach(), layer.stride)
        if any(grads):
            out.backward(th.ones_like(out))

    return median_ms(run, repeats)


def conv_layers_section(frames: int = 256, repeats: int = 20) -> None:
    th.manual_seed(0)
    encoder = AgentImageCNN(spaces.Box(0, 255, (2, 64, 64), np.uint8), 1)
    layers = [module for module in encoder.convs if isinstance(module, AgentConv2d)]
    print(f"the encoder's convolutions, {frames} frames of one agent, channels_last, ms (backward: grad of what it names)")
    header = ["forward", "bwd input", "bwd weight", "bwd both", "both/fwd", "weight, fp32"]
    print(f"{'precision':<9}  {'layer':<24}  " + "  ".join(f"{name:>{max(len(name), 7)}}" for name in header))
    for bf16 in (False, True) if bf16_supported(th.device("cpu")) else (False,):
        x = th.rand(frames, 2, 64, 64).contiguous(memory_format=th.channels_last)
        for layer in layers:
            weight = layer.weight.detach().contiguous(memory_format=th.channels_last)
            shape = f"{tuple(x.shape[1:])} -> {layer.agent_out_channels}"
            grads = ((False, False), (True, False), (False, True), (True, True))
            forward, *passes = (conv_pass_ms(x, weight, layer, bf16, each, repeats) for each in grads)
            backward = [each - forward for each in passes]
            fp32_weight = f"{weight_grad_in_fp32(x, weight, layer, repeats):12.2f}" if bf16 else f"{'-':>12}"
            print(f"{'bf16' if bf16 else 'fp32':<9}  {shape:<24}  {forward:7.2f}  {backward[0]:9.2f}  {backward[1]:10.2f}  "
                  f"{backward[2]:8.2f}  {backward[2] / forward:8.1f}  {fp32_weight}")  # fmt: skip
            with th.no_grad():
                x = th.relu(nn.functional.conv2d(x, weight, layer.bias, layer.stride))


SECTIONS = ("convs", "adam", "clwpo_update", "masac_encoder", "masac_update", "channels_last", "frames", "conv_layers")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS)
    parser.add_argument("--batches", type=int, nargs="+", default=[4, 16, 32, 64, 128, 256])
    parser.add_argument("--tasks", nargs="+", default=["cooperative_pong", "pistonball_5"])
    parser.add_argument("--n-updates", type=int, default=8)
    parser.add_argument("--bf16", action="store_true", help="convs and the updates under bf16 autocast (native bf16)")
    args = parser.parse_args()
    start_ticks = cpu_ticks()
    print(f"$ python {' '.join(sys.argv)}")
    precision = "bf16 sections" if args.bf16 else "fp32"
    print(f"machine: {cpu_description()}, {th.get_num_threads()} torch threads, torch {th.__version__}, {precision}")
    sections = {
        "convs": lambda: convs_section(args.batches, args.bf16),
        "adam": adam_section,
        "clwpo_update": lambda: clwpo_update_section(args.tasks, args.n_updates, args.bf16),
        "masac_encoder": masac_section,
        "masac_update": lambda: masac_update_section(args.n_updates, args.bf16),
        "channels_last": channels_last_section,
        "frames": lambda: frames_section(args.tasks, args.n_updates),
        "conv_layers": conv_layers_section,
    }
    for name in args.sections:
        print()
        sections[name]()
    print(f"\n{steal_report(start_ticks)}")


if __name__ == "__main__":
    main()
