"""Where the update work is spent (an early update boost) and gap-scaled temperatures."""

import pytest
import torch as th

import sb3_clwpo.clwpo.clwpo as clwpo_module
from sb3_clwpo import CLWPO, MASAC
from sb3_clwpo.common.gap_scale import ActionGapScale
from tests.conftest import TINY_CLWPO, tiny_env


def test_update_boost_falls_linearly_to_the_gradient_steps() -> None:
    model = CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "update_boost": (4, 10)})
    steps = []
    # 10 env steps of 2 copies of 5 agents span 100 agent-steps; learning_starts 60: 0, 1/2, all and past the span
    for timesteps in (60, 110, 160, 500):
        model.num_timesteps = timesteps
        steps.append([model._boosted(1) for _ in range(4)])
    # 4x, then 2.5x (the halves carried over), then 1x from the end of the span on.
    assert steps == [[4, 4, 4, 4], [2, 3, 2, 3], [1, 1, 1, 1], [1, 1, 1, 1]]
    assert CLWPO("CnnPolicy", tiny_env(), **TINY_CLWPO)._boosted(3) == 3


def test_update_boost_counts_the_updates_of_learn() -> None:
    counts = {}
    for boost in (None, (3, 1000)):
        model = MASAC("CnnPolicy", tiny_env(), learning_starts=40, batch_size=4, buffer_size=500, train_freq=2,
                      update_boost=boost, seed=0)  # fmt: skip
        model.learn(200)
        counts[boost] = model._n_updates
    # Over the boost's first 160 agent-steps its factor stays near 3.
    assert counts[None] > 0 and 2.8 * counts[None] <= counts[(3, 1000)] <= 3 * counts[None] + 1


@pytest.mark.parametrize(
    ("boost", "match"),
    [((4,), r"update_boost must be \(factor, steps\)"), ((0.5, 10), r"update_boost\[0\] \(factor\)"),
     ((2, 0), r"update_boost\[1\] \(steps\)")],
)  # fmt: skip
def test_update_boost_bad_values_are_named(boost: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "update_boost": boost})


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
