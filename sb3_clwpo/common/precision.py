"""Mixed precision for network passes: bf16 autocast on CPUs that support it, fp32 weights and losses."""

import contextlib

import torch as th


def bf16_supported(device: th.device) -> bool:
    """Whether bf16 autocast is worth using on ``device`` (CPU with native bf16 support, or CUDA with bf16)."""
    if device.type == "cuda":
        return th.cuda.is_bf16_supported()
    if device.type == "cpu":
        return bool(th.backends.mkldnn.is_available() and th.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def resolve_mixed_precision(mixed_precision: bool | str, device: th.device) -> bool:
    """``"auto"``: on where supported; ``True``: on (error if unsupported); ``False``: off."""
    if mixed_precision == "auto":
        return bf16_supported(device)
    if mixed_precision is True:
        if not bf16_supported(device):
            raise ValueError(f"mixed_precision=True but bf16 is not supported on {device}; use 'auto' or False.")
        return True
    if mixed_precision is False:
        return False
    raise ValueError(f"mixed_precision must be 'auto', True or False, got {mixed_precision!r}.")


def autocast(device: th.device, enabled: bool) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` when ``enabled``; a no-op context otherwise."""
    if not enabled:
        return contextlib.nullcontext()
    return th.autocast(device_type=device.type, dtype=th.bfloat16)
