"""The task registry (``common/tasks.py``): PettingZoo's own envs, without the frame they render and drop, and the
team metrics they report (pursuit's evaders caught)."""

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pettingzoo.butterfly import cooperative_pong_v6, pistonball_v6
from pettingzoo.utils.env import ParallelEnv

from sb3_clwpo.common.tasks import PIXEL_RENDER_MODE, TASK_EPISODE_METRICS, TASKS
from sb3_clwpo.common.team_metrics import TEAM_METRICS_KEY
from tests.env_helpers import CATCHY_PURSUIT

try:
    from pettingzoo.sisl import pursuit_v6 as pursuit
except ImportError:  # PettingZoo < 1.28
    from pettingzoo.sisl import pursuit_v5 as pursuit  # type: ignore[no-redef]

MAX_CYCLES = 20
# PettingZoo's parallel_env of each task with the registry's settings: what the registry rebuilds.
PLAIN: dict[str, Callable[[], ParallelEnv]] = {
    "pistonball_5": lambda: pistonball_v6.parallel_env(
        n_pistons=5, continuous=False, max_cycles=MAX_CYCLES, render_mode=PIXEL_RENDER_MODE
    ),
    "cooperative_pong": lambda: cooperative_pong_v6.parallel_env(max_cycles=MAX_CYCLES, render_mode=PIXEL_RENDER_MODE),
    "pursuit": lambda: pursuit.parallel_env(n_pursuers=6, n_evaders=20, n_catch=3, max_cycles=MAX_CYCLES),
}


def play(env: ParallelEnv, steps: int, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], int]:
    """``steps`` team steps of fixed random actions (resetting after each end) and the raw env's observe calls."""
    calls = [0]
    raw_observe = type(env.unwrapped).observe

    def observe(self: Any, agent: str) -> Any:
        calls[0] += 1
        return raw_observe(self, agent)

    monkeypatch.setattr(type(env.unwrapped), "observe", observe)
    rng = np.random.default_rng(0)
    record: list[Any] = [env.reset(seed=7)[0]]
    for _ in range(steps):
        actions = {agent: int(rng.integers(env.action_space(agent).n)) for agent in env.agents}
        record.append(env.step(actions)[:4])
        if not env.agents:
            record.append(env.reset()[0])
    monkeypatch.undo()
    env.close()
    return record, calls[0]


@pytest.mark.parametrize("task", sorted(PLAIN))
def test_registry_envs_step_as_pettingzoos_parallel_env(task: str, monkeypatch: pytest.MonkeyPatch) -> None:
    steps = 2 * MAX_CYCLES + 5  # across two episode ends
    ours, our_calls = play(TASKS[task](max_cycles=MAX_CYCLES), steps, monkeypatch)
    theirs, their_calls = play(PLAIN[task](), steps, monkeypatch)
    assert len(ours) == len(theirs) == steps + 3
    for mine, plain in zip(ours, theirs, strict=True):
        if isinstance(mine, dict):  # a reset's observations
            assert mine.keys() == plain.keys() and all(np.array_equal(mine[a], plain[a]) for a in mine)
            continue
        for part, plain_part in zip(mine, plain, strict=True):  # observations, rewards, terminations, truncations
            assert part.keys() == plain_part.keys()
            assert all(np.array_equal(part[agent], plain_part[agent]) for agent in part)
    # Each agent's frame is cut from the screen once per step (and at each reset), where PettingZoo cuts it twice.
    n_agents = len(ours[0])
    assert our_calls == n_agents * (steps + 3)
    assert their_calls == our_calls + n_agents * steps


def test_pursuit_steps_report_the_evaders_caught() -> None:
    max_cycles = 5
    env = TASKS["pursuit"](max_cycles=max_cycles, **CATCHY_PURSUIT)  # seed 0 catches 2, 2, 2, 3, 5 evaders
    _, reset_infos = env.reset(seed=0)
    # Not at reset: SuperSuit merges reset infos over the last step's, which would overwrite the episode's count.
    assert not any(TEAM_METRICS_KEY in info for info in reset_infos.values())
    rng = np.random.default_rng(0)
    counts = []
    for _ in range(max_cycles):
        *_, infos = env.step({agent: int(rng.integers(env.action_space(agent).n)) for agent in env.agents})
        caught = int(env.unwrapped.env.evaders_gone.sum())  # type: ignore[attr-defined]
        assert set(infos) == set(env.possible_agents)
        for info in infos.values():
            assert info[TEAM_METRICS_KEY] == {"evaders_caught": caught}
            assert type(info[TEAM_METRICS_KEY]["evaders_caught"]) is int
        counts.append(caught)
    assert counts[-1] > 0 and counts == sorted(counts)  # caught evaders stay caught
    assert not env.agents  # the episode ended at max_cycles, with the count of its last step above
    env.reset(seed=0)
    assert env.unwrapped.env.evaders_gone.sum() == 0  # type: ignore[attr-defined]
    # The metric the episode logs declare for pursuit is the one its steps report.
    assert TASK_EPISODE_METRICS == {"pursuit": ("evaders_caught",)}
