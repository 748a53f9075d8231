"""Mixed precision for network passes: bf16 autocast on CPUs that support it, fp32 weights and losses."""

import contextlib

import torch as th


def _cpu_bf16_native() -> bool:
    """Whether the CPU has bf16 arithmetic in hardware (AVX512-BF16 or AMX), as PyTorch detects it."""
    # oneDNN also runs bf16 on AVX512 CPUs without either, by converting to fp32 and back: there one CLWPO update
    # takes 2.6x its fp32 time (Ice Lake Xeon, benchmarks/results/hardware/throughput/icelake.txt), so "auto" must not pick it.
    checks = [getattr(th.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    return any(check is not None and bool(check()) for check in checks)


def _cpu_bf16_runs() -> bool:
    """Whether oneDNN runs bf16 on this CPU at all: natively, or emulated on AVX512 CPUs (not on AVX2-only ones)."""
    return bool(th.backends.mkldnn.is_available() and th.ops.mkldnn._is_mkldnn_bf16_supported())


def bf16_runs(device: th.device) -> bool:
    """Whether bf16 autocast runs on ``device`` at all (on CPU, natively or emulated by oneDNN)."""
    if device.type == "cuda":
        return th.cuda.is_bf16_supported()
    if device.type == "cpu":
        return _cpu_bf16_runs()
    return False


def bf16_supported(device: th.device) -> bool:
    """Whether bf16 autocast is worth using on ``device``: a CPU with native bf16 (AVX512-BF16 or AMX), or CUDA."""
    if device.type == "cpu":
        return bf16_runs(device) and _cpu_bf16_native()
    return bf16_runs(device)


def resolve_mixed_precision(mixed_precision: bool | str, device: th.device) -> bool:
    """
    ``"auto"``: on where bf16 is native (``bf16_supported``); ``True``: on wherever it runs, emulated included (error
    where it cannot); ``False``: off.
    """
    if mixed_precision == "auto":
        return bf16_supported(device)
    if mixed_precision is True:
        if not bf16_runs(device):
            raise ValueError(f"mixed_precision=True but bf16 autocast does not run on {device}; use 'auto' or False.")
        return True
    if mixed_precision is False:
        return False
    raise ValueError(f"mixed_precision must be 'auto', True or False, got {mixed_precision!r}.")


def autocast(device: th.device, enabled: bool) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` when ``enabled``; a no-op context otherwise."""
    if not enabled:
        return contextlib.nullcontext()
    return th.autocast(device_type=device.type, dtype=th.bfloat16)
