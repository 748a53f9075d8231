"""
The mixed-precision paths on every CPU: ``mixed_precision="auto"`` turns bf16 autocast on only where the CPU has
native bf16, so on other machines the default suite would never build or train a bf16 model. These tests make
``bf16_supported`` say yes (autocast runs everywhere, emulated where the CPU lacks bf16) and run each algorithm's
bf16 construction, update, save/load and prediction.
"""

import math
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_clwpo import CLWPO, MAMBA, MAPPO, MASAC
from sb3_clwpo.common import precision
from sb3_clwpo.common.layers import AgentConv2d
from tests.conftest import TINY_CLWPO, TINY_MAMBA, TINY_MAPPO, TINY_MASAC, tiny_env

CONFIGS: dict[type[BaseAlgorithm], tuple[dict[str, Any], int]] = {
    MASAC: (TINY_MASAC, 80),
    CLWPO: (TINY_CLWPO, 80),
    MAPPO: (TINY_MAPPO, 64),
    MAMBA: (TINY_MAMBA, 80),
}


@pytest.fixture
def bf16_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    """A CPU that reports native bf16, whatever this one has."""
    monkeypatch.setattr(precision, "bf16_supported", lambda device: True)
    monkeypatch.setattr(precision, "bf16_runs", lambda device: True)  # what mixed_precision=True checks


@pytest.mark.parametrize("model_class", list(CONFIGS), ids=lambda cls: cls.__name__)
def test_each_algorithm_trains_saves_and_predicts_in_bf16(model_class: type, bf16_cpu: None, tmp_path) -> None:
    kwargs, steps = CONFIGS[model_class]
    env = tiny_env(frame_stack=1) if model_class is MAMBA else tiny_env()
    model = model_class("CnnPolicy", env, mixed_precision=True, seed=0, **kwargs)
    assert model.use_mixed_precision and model.policy.mixed_precision
    # The encoders' convolutions run under autocast with channels_last weights (the layout bf16 kernels want).
    convs = [module for module in model.policy.modules() if isinstance(module, AgentConv2d)]
    assert convs and all(conv.weight.is_contiguous(memory_format=th.channels_last) for conv in convs)
    model.learn(steps)
    assert all(th.isfinite(param).all() for param in model.policy.parameters())
    # Parameters stay fp32 (autocast casts per pass; the optimizers step fp32 weights).
    assert {param.dtype for param in model.policy.parameters()} == {th.float32}

    obs = env.reset()
    starts = np.ones(env.num_envs, dtype=bool)
    actions, _ = model.predict(obs, episode_start=starts, deterministic=True)
    model.save(tmp_path / "model")
    loaded = model_class.load(tmp_path / "model", env=env)
    assert loaded.use_mixed_precision
    loaded_actions, _ = loaded.predict(obs, episode_start=starts, deterministic=True)
    np.testing.assert_array_equal(actions, loaded_actions)


def test_mappo_orthogonal_init_of_channels_last_encoders(bf16_cpu: None) -> None:
    """Under mixed precision MAPPO's encoder weights are channels_last before the orthogonal init reaches them."""
    model = MAPPO("CnnPolicy", tiny_env(), mixed_precision=True, seed=0, **TINY_MAPPO)
    conv = next(module for module in model.policy.modules() if isinstance(module, AgentConv2d))
    assert conv.weight.is_contiguous(memory_format=th.channels_last)
    # Orthogonal rows (out_channels <= in_channels x kernel area here), scaled by the gain sqrt(2).
    rows = conv.weight.detach().reshape(conv.weight.shape[0], -1)
    assert rows.shape[0] <= rows.shape[1]
    th.testing.assert_close(rows @ rows.T, 2.0 * th.eye(rows.shape[0]), atol=1e-4, rtol=0)
    assert math.isclose(float(conv.bias.detach().abs().max()), 0.0)


@pytest.mark.parametrize(
    ("avx512_bf16", "amx", "emulated", "auto"),
    [(False, False, True, False), (True, False, True, True), (False, True, True, True), (False, False, False, False)],
)
def test_auto_precision_needs_native_bf16(
    monkeypatch: pytest.MonkeyPatch, avx512_bf16: bool, amx: bool, emulated: bool, auto: bool
) -> None:
    """oneDNN runs bf16 on any AVX512 CPU, emulated where it lacks AVX512-BF16 and AMX (2.6x slower there): "auto"
    turns it on only where it is native; ``True`` runs it wherever it runs at all."""
    monkeypatch.setattr(th.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    monkeypatch.setattr(th.cpu, "_is_amx_tile_supported", lambda: amx)
    # What oneDNN reports, patched as a whole: on an AVX2-only CPU it runs no bf16, whatever mkldnn.is_available says.
    monkeypatch.setattr(precision, "_cpu_bf16_runs", lambda: emulated)
    cpu = th.device("cpu")
    assert precision.resolve_mixed_precision("auto", cpu) is auto
    assert precision.resolve_mixed_precision(False, cpu) is False
    if emulated:
        assert precision.resolve_mixed_precision(True, cpu) is True
    else:
        with pytest.raises(ValueError, match="mixed_precision=True but bf16 autocast does not run"):
            precision.resolve_mixed_precision(True, cpu)
