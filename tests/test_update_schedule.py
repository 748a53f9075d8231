"""Where the update work is spent: an early update boost."""

import pytest

from sb3_clwpo import CLWPO, MASAC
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
