"""Where the update work is spent (early update boost, world-model pretraining, recent replay); gap-scaled temperatures."""

from typing import Any

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

import sb3_clwpo.clwpo.clwpo as clwpo_module
from sb3_clwpo import CLWPO, MASAC
from sb3_clwpo.common.buffers import MultiAgentSequenceReplayBuffer
from sb3_clwpo.common.gap_scale import ActionGapScale
from tests.conftest import TINY_CLWPO, tiny_env


def test_update_boost_falls_linearly_to_the_gradient_steps() -> None:
    model = CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "update_boost": (4, 100)})
    steps = []
    for timesteps in (60, 110, 160, 500):  # learning_starts 60: 0, 1/2, all and past the span
        model.num_timesteps = timesteps
        steps.append([model._boosted(1) for _ in range(4)])
    # 4x, then 2.5x (the halves carried over), then 1x from the end of the span on.
    assert steps == [[4, 4, 4, 4], [2, 3, 2, 3], [1, 1, 1, 1], [1, 1, 1, 1]]
    assert CLWPO("CnnPolicy", tiny_env(), **TINY_CLWPO)._boosted(3) == 3


def test_update_boost_counts_the_updates_of_learn() -> None:
    counts = {}
    for boost in (None, (3, 10_000)):
        model = MASAC("CnnPolicy", tiny_env(), learning_starts=40, batch_size=4, buffer_size=500, train_freq=2,
                      update_boost=boost, seed=0)  # fmt: skip
        model.learn(200)
        counts[boost] = model._n_updates
    # Over the boost's first 160 agent-steps its factor stays near 3.
    assert counts[None] > 0 and 2.8 * counts[None] <= counts[(3, 10_000)] <= 3 * counts[None] + 1


@pytest.mark.parametrize(
    ("boost", "match"),
    [((4,), r"update_boost must be \(factor, agent_steps\)"), ((0.5, 10), r"update_boost\[0\] \(factor\)"),
     ((2, 0), r"update_boost\[1\] \(agent_steps\)")],
)  # fmt: skip
def test_update_boost_bad_values_are_named(boost: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "update_boost": boost})


def test_world_model_pretraining_steps_the_world_model_alone_once(monkeypatch: pytest.MonkeyPatch) -> None:
    model = CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "world_model_pretraining": 5}, seed=0)
    stepped: list[str] = []
    step = model._step
    monkeypatch.setattr(model, "_step", lambda optimizer, loss, name: (stepped.append(name), step(optimizer, loss, name)))
    model.learn(80)  # learning_starts 60, train_freq 2: the first train call pretrains, then full updates
    assert stepped[:5] == ["world_model/total"] * 5
    assert stepped[5] == "teammates/loss" and stepped.count("world_model/total") == 5
    assert model._pretrained == 5 and model._n_updates > 0
    with pytest.raises(ValueError, match="world_model_pretraining"):
        CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "world_model_pretraining": -1})


def _filled_buffer(**kwargs: float) -> MultiAgentSequenceReplayBuffer:
    buffer = MultiAgentSequenceReplayBuffer(
        400, spaces.Box(0, 1, (2,), np.float32), spaces.Discrete(3), "cpu", n_envs=4, n_agents=2, seq_len=3, **kwargs
    )
    for step in range(150):  # 2 copies; row k holds step k - 1 (the first add also writes the reset row)
        obs = np.full((4, 2), step, np.float32)
        buffer.add(obs, obs, np.zeros(4, np.int64), np.zeros(4, np.float32), np.zeros(4, bool), [{} for _ in range(4)])
    return buffer


def test_recent_replay_draws_its_share_from_the_newest_windows() -> None:
    np.random.seed(0)
    uniform = _filled_buffer().sample(2000).observations[:, 0, 0, 0].numpy()
    recent = _filled_buffer(recent_fraction=0.5, recent_rows=20).sample(2000).observations[:, 0, 0, 0].numpy()
    # 151 rows per copy: window starts 0..148, the newest 20 from row 129 on, which holds step 128.
    newest = recent >= 128
    assert abs(float((uniform >= 128).mean()) - 20 / 149) < 0.03
    assert abs(float(newest.mean()) - (0.5 + 0.5 * 20 / 149)) < 0.04
    assert recent.max() <= 147 and recent.min() >= 0
    with pytest.raises(ValueError, match="recent_fraction"):
        _filled_buffer(recent_fraction=1.5)


def test_action_gap_scale_is_a_bias_corrected_mean_per_agent() -> None:
    scale = ActionGapScale(2, decay=0.5)
    assert th.equal(scale.scale(), th.ones(2))
    q = th.tensor([[[0.0, 1.0, 3.0], [1.0, 1.0, 1.0]], [[0.0, 0.0, 1.0], [2.0, 0.0, 0.0]]])  # (B=2, n=2, A=3)
    scale.update(q, th.tensor([[1.0, 1.0], [1.0, 0.0]]))  # agent 0's gaps 3 and 1, agent 1's 0 (its 2 is masked)
    th.testing.assert_close(scale.scale(), th.tensor([2.0, 1e-2]))
    scale.update(q[:1], th.ones(1, 2))  # gaps 3 and 0: (0.5 * 0.5 * 2 + 0.5 * 3) / 0.75
    th.testing.assert_close(scale.scale(), th.tensor([(0.5 + 1.5) / 0.75, 1e-2]))
    scale.update(th.zeros(4, 2), th.ones(4, 2))  # continuous actions have no gap: nothing changes
    th.testing.assert_close(scale.scale(), th.tensor([(0.5 + 1.5) / 0.75, 1e-2]))


def test_gap_scaled_temperature_reaches_the_actor_and_critic_losses(monkeypatch: pytest.MonkeyPatch) -> None:
    model = CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "gap_scaled_temperature": True}, seed=0)
    model.learn(100)
    scale = model.gap_scale.scale().clone()
    assert model.gap_scale.weight > 0 and not th.allclose(scale, th.ones_like(scale))
    seen: dict[str, th.Tensor] = {}
    actor_loss, critic_loss = clwpo_module.soft_actor_loss, clwpo_module.soft_critic_loss

    def actor(*args: object) -> object:
        seen["actor"] = args[-1]  # type: ignore[assignment]
        return actor_loss(*args)  # type: ignore[arg-type]

    def critic(*args: object) -> object:
        seen["critic"] = args[-2]  # type: ignore[assignment]
        return critic_loss(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(clwpo_module, "soft_actor_loss", actor)
    monkeypatch.setattr(clwpo_module, "soft_critic_loss", critic)
    model.train(1, model.batch_size)
    expected = model.log_ent_coef.detach().exp()  # (after the step: the temperatures moved by at most the lr)
    th.testing.assert_close(seen["actor"], seen["critic"])
    th.testing.assert_close(seen["actor"], expected * scale, rtol=0.02, atol=0.0)


def test_a_buffer_pickled_before_recent_replay_samples_uniformly(tmp_path: Any) -> None:
    buffer = _filled_buffer()
    del buffer.recent_fraction, buffer.recent_rows  # as a checkpoint written before the options had them
    save_to_pkl(tmp_path / "buffer.pkl", buffer)
    loaded = load_from_pkl(tmp_path / "buffer.pkl")
    assert (loaded.recent_fraction, loaded.recent_rows) == (0.0, 1000)
    np.random.seed(1)
    windows = loaded.sample(8).observations
    np.random.seed(1)
    th.testing.assert_close(windows, _filled_buffer().sample(8).observations)
