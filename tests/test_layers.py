"""Agent-batched layers, encoders and action heads against their per-agent reference computations."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_clwpo.common import encoders
from sb3_clwpo.common.distributions import CategoricalHead, TanhGaussianHead, make_action_head
from sb3_clwpo.common.encoders import AgentGridCNN, AgentImageCNN, AgentMLPEncoder, make_agent_encoder
from sb3_clwpo.common.layers import AgentConv2d, AgentLinear, AgentMLP
from sb3_clwpo.common.policies import fused_optimizer_kwargs


def test_agent_linear_equals_one_linear_per_agent() -> None:
    th.manual_seed(0)
    layer = AgentLinear(3, 4, 5)
    x = th.randn(2, 7, 3, 4)
    out = layer(x)
    assert out.shape == (2, 7, 3, 5)
    for agent in range(3):
        expected = x[..., agent, :] @ layer.weight[agent] + layer.bias[agent]
        th.testing.assert_close(out[..., agent, :], expected)


def test_agent_linear_shared_uses_one_weight() -> None:
    layer = AgentLinear(3, 4, 5, shared=True)
    assert layer.weight.shape == (1, 4, 5)
    x = th.randn(6, 3, 4)
    th.testing.assert_close(layer(x), x @ layer.weight[0] + layer.bias[0])
    with pytest.raises(ValueError, match="expects"):
        layer(th.randn(6, 2, 4))


def test_agent_mlp_agents_are_independent() -> None:
    th.manual_seed(0)
    mlp = AgentMLP(3, 4, [8], 2, layer_norm=True)
    x = th.randn(5, 3, 4)
    x2 = x.clone()
    x2[:, 1] += 1.0
    out, out2 = mlp(x), mlp(x2)
    th.testing.assert_close(out[:, [0, 2]], out2[:, [0, 2]])
    assert not th.allclose(out[:, 1], out2[:, 1])


def test_agent_conv_is_a_grouped_conv_of_per_agent_convs() -> None:
    th.manual_seed(0)
    conv = AgentConv2d(2, 3, 4, kernel_size=3, stride=2)
    x = th.randn(5, 2 * 3, 9, 9)
    out = conv(x)
    for agent in range(2):
        ref = nn.functional.conv2d(
            x[:, 3 * agent : 3 * (agent + 1)],
            conv.weight[4 * agent : 4 * (agent + 1)],
            conv.bias[4 * agent : 4 * (agent + 1)],
            stride=2,
        )
        th.testing.assert_close(out[:, 4 * agent : 4 * (agent + 1)], ref)


def test_agent_conv_agent_forward_is_its_block_of_the_grouped_conv() -> None:
    th.manual_seed(0)
    conv = AgentConv2d(3, 2, 4, kernel_size=3, stride=2, padding=1)
    x = th.randn(5, 3 * 2, 9, 9)
    grouped = conv(x)
    for agent in range(3):
        alone = conv.agent_forward(x[:, 2 * agent : 2 * (agent + 1)], agent)
        assert alone.is_contiguous(memory_format=th.channels_last)
        th.testing.assert_close(alone, grouped[:, 4 * agent : 4 * (agent + 1)], atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize(
    ("encoder_class", "space"),
    [(AgentImageCNN, spaces.Box(0, 255, (2, 36, 36), np.uint8)), (AgentGridCNN, spaces.Box(0.0, 20.0, (3, 7, 7), np.float32))],
)
def test_per_agent_conv_path_equals_the_grouped_path(
    encoder_class: type, space: spaces.Box, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Large batches run one agent at a time (``PER_AGENT_CONV_MIN_BATCH``): same features, same gradients."""
    th.manual_seed(0)
    encoder = encoder_class(space, 3, 16)
    obs = th.as_tensor(np.stack([[space.sample() for _ in range(3)] for _ in range(8)]))

    def features_and_grads(threshold: int) -> tuple[th.Tensor, list[th.Tensor]]:
        monkeypatch.setattr(encoders, "PER_AGENT_CONV_MIN_BATCH", threshold)
        encoder.zero_grad()
        features = encoder(obs)
        (features * th.linspace(-1.0, 1.0, features.numel()).view_as(features)).sum().backward()
        return features.detach(), [param.grad.clone() for param in encoder.parameters() if param.grad is not None]

    per_agent, per_agent_grads = features_and_grads(1)
    grouped, grouped_grads = features_and_grads(10**9)
    th.testing.assert_close(per_agent, grouped, atol=1e-5, rtol=1e-4)
    assert len(per_agent_grads) == len(grouped_grads) == len(list(encoder.parameters()))
    for fast, reference in zip(per_agent_grads, grouped_grads, strict=True):
        th.testing.assert_close(fast, reference, atol=1e-5 * float(reference.abs().max()), rtol=1e-3)


def test_per_agent_convs_start_at_a_larger_batch_under_bf16_autocast() -> None:
    """The loop over agents pays from 64 frames per agent in fp32 but only from 256 under bf16 autocast, on CPU."""
    cpu = th.device("cpu")
    fp32, bf16 = encoders.PER_AGENT_CONV_MIN_BATCH, encoders.PER_AGENT_CONV_MIN_BATCH_BF16
    assert fp32 < bf16
    assert not encoders._per_agent_convs(fp32 - 1, cpu) and encoders._per_agent_convs(fp32, cpu)
    with th.autocast("cpu", dtype=th.bfloat16):
        assert not encoders._per_agent_convs(fp32, cpu) and not encoders._per_agent_convs(bf16 - 1, cpu)
        assert encoders._per_agent_convs(bf16, cpu)
    assert not encoders._per_agent_convs(10**6, th.device("meta"))


def test_frames_are_scaled_in_the_dtype_the_convolutions_run_in() -> None:
    """uint8 frames become obs / 255 in float32, or in bf16 under autocast; float inputs are never scaled in place."""
    encoder = AgentImageCNN(spaces.Box(0, 255, (2, 36, 36), np.uint8), 2, 16)
    frames = th.arange(256, dtype=th.uint8).repeat(4)  # every uint8 value
    reference = frames.double() / 255.0
    scaled = encoder._scaled(frames)
    assert scaled.dtype == th.float32
    th.testing.assert_close(scaled.double(), reference, rtol=2**-22, atol=0.0)  # two float32 roundings
    with th.autocast("cpu", dtype=th.bfloat16):
        scaled = encoder._scaled(frames)
    assert scaled.dtype == th.bfloat16
    th.testing.assert_close(scaled.double(), reference, rtol=2**-8, atol=0.0)  # half a bf16 step plus float32's
    grid = AgentGridCNN(spaces.Box(0.0, 20.0, (3, 7, 7), np.float32), 2, 16)
    values = th.rand(3, 7, 7) * 20.0
    original = values.clone()
    with th.autocast("cpu", dtype=th.bfloat16):
        assert grid._scaled(values).dtype == th.bfloat16
    assert grid._scaled(values) is not values and th.equal(values, original)


def test_shared_encoder_features_do_not_depend_on_the_batch_layout() -> None:
    """Training batches of a shared-weight encoder run in channels_last: the same features as one frame at a time."""
    th.manual_seed(0)
    space = spaces.Box(0, 255, (2, 36, 36), np.uint8)
    encoder = AgentImageCNN(space, 2, 16, shared=True)
    obs = th.as_tensor(np.stack([[space.sample() for _ in range(2)] for _ in range(encoders.PER_AGENT_CONV_MIN_BATCH)]))
    one_by_one = th.cat([encoder(obs[row : row + 1]) for row in range(len(obs))])
    th.testing.assert_close(encoder(obs), one_by_one, atol=1e-5, rtol=1e-4)


def test_adam_is_fused_unless_an_implementation_is_chosen() -> None:
    assert fused_optimizer_kwargs(th.optim.Adam, None) == {"fused": True}
    assert fused_optimizer_kwargs(th.optim.AdamW, {"eps": 1e-5}) == {"eps": 1e-5, "fused": True}
    assert fused_optimizer_kwargs(th.optim.Adam, {"foreach": True}) == {"foreach": True}
    assert fused_optimizer_kwargs(th.optim.Adam, {"fused": False}) == {"fused": False}
    assert fused_optimizer_kwargs(th.optim.SGD, {"momentum": 0.9}) == {"momentum": 0.9}


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize(
    ("encoder_class", "space"),
    [
        (AgentImageCNN, spaces.Box(0, 255, (2, 36, 36), np.uint8)),
        (AgentGridCNN, spaces.Box(0.0, 20.0, (3, 7, 7), np.float32)),
        (AgentMLPEncoder, spaces.Box(-1.0, 1.0, (6,), np.float32)),
    ],
)
def test_encoders_shapes_and_decentralisation(encoder_class: type, space: spaces.Box, shared: bool) -> None:
    th.manual_seed(0)
    encoder = encoder_class(space, 3, 16, shared)
    obs = th.as_tensor(np.stack([[[space.sample() for _ in range(3)] for _ in range(4)] for _ in range(2)]))
    features = encoder(obs)
    assert features.shape == (2, 4, 3, 16)
    # Agent 1's features depend on agent 1's observation only (decentralised execution).
    other = obs.clone()
    other[:, :, 2] = th.as_tensor(space.sample())
    changed = encoder(other)
    th.testing.assert_close(features[:, :, :2], changed[:, :, :2])


def test_shared_encoder_gives_same_features_for_same_obs() -> None:
    space = spaces.Box(0, 255, (1, 36, 36), np.uint8)
    encoder = AgentImageCNN(space, 3, 8, shared=True)
    obs = th.as_tensor(space.sample()).expand(2, 3, 1, 36, 36)
    features = encoder(obs)
    th.testing.assert_close(features[:, 0], features[:, 2])


def test_make_agent_encoder_choices_and_errors() -> None:
    image = spaces.Box(0, 255, (1, 64, 64), np.uint8)
    grid = spaces.Box(0.0, 20.0, (3, 7, 7), np.float32)
    vector = spaces.Box(-1.0, 1.0, (5,), np.float32)
    assert isinstance(make_agent_encoder("CnnPolicy", image, 2, 8), AgentImageCNN)
    assert isinstance(make_agent_encoder("CnnPolicy", grid, 2, 8), AgentGridCNN)
    assert isinstance(make_agent_encoder("MlpPolicy", grid, 2, 8), AgentMLPEncoder)
    with pytest.raises(ValueError, match='Use "CnnPolicy"'):
        make_agent_encoder("MlpPolicy", image, 2, 8)
    with pytest.raises(ValueError, match="MlpPolicy"):
        make_agent_encoder("CnnPolicy", vector, 2, 8)
    with pytest.raises(TypeError, match="Box observations"):
        make_agent_encoder("CnnPolicy", spaces.Discrete(3), 2, 8)
    with pytest.raises(ValueError, match="Unknown policy"):
        make_agent_encoder("LstmPolicy", image, 2, 8)


def test_categorical_head_straight_through() -> None:
    th.manual_seed(0)
    head = CategoricalHead(4)
    logits = th.randn(6, 2, 4, requires_grad=True)
    sample = head.sample(logits)
    assert sample.action.shape == (6, 2) and sample.action.dtype == th.int64
    # Forward value: exactly the one-hot of the sampled action.
    th.testing.assert_close(sample.encoded.detach(), nn.functional.one_hot(sample.action, 4).float())
    # Backward: the gradient of the probabilities.
    weights = th.randn(6, 2, 4)
    (sample.encoded * weights).sum().backward()
    logits2 = logits.detach().clone().requires_grad_(True)
    (th.softmax(logits2, -1) * weights).sum().backward()
    th.testing.assert_close(logits.grad, logits2.grad)
    th.testing.assert_close(sample.log_prob, th.log_softmax(logits, -1).gather(-1, sample.action[..., None]).squeeze(-1))
    greedy = head.sample(logits, deterministic=True)
    assert th.equal(greedy.action, logits.argmax(-1))


def test_tanh_gaussian_log_prob_matches_change_of_variables() -> None:
    th.manual_seed(0)
    head = TanhGaussianHead(2)
    params = th.randn(5, 3, 4)
    sample = head.sample(params)
    assert sample.action.shape == (5, 3, 2) and float(sample.action.abs().max()) < 1.0
    mean, log_std = params.chunk(2, -1)
    pre_tanh = th.atanh(sample.action.clamp(-0.999999, 0.999999))
    expected = th.distributions.Normal(mean, log_std.clamp(-5, 2).exp()).log_prob(pre_tanh) - th.log(1 - sample.action**2)
    th.testing.assert_close(sample.log_prob, expected.sum(-1), atol=2e-3, rtol=1e-3)
    th.testing.assert_close(head.sample(params, deterministic=True).action, th.tanh(mean))


def test_make_action_head_errors() -> None:
    assert isinstance(make_action_head(spaces.Discrete(3)), CategoricalHead)
    assert isinstance(make_action_head(spaces.Box(-1, 1, (2,))), TanhGaussianHead)
    with pytest.raises(TypeError, match="Discrete and 1-D Box"):
        make_action_head(spaces.MultiDiscrete([2, 3]))
