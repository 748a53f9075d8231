"""
The task registry: ``TASKS`` maps each name to a factory of its PettingZoo ``ParallelEnv`` (the paper's settings).

Butterfly envs are built with ``render_mode="rgb_array"``: PettingZoo 1.27-1.28 only redraws the screen their
observations are cut from when a render mode is set.

The registry builds each ``ParallelEnv`` as PettingZoo's ``parallel_env`` does (``aec_to_parallel`` of the AEC env)
with one difference: PettingZoo's converter calls ``last()`` before each agent's step and drops the observation it
renders, so every agent's frame was cut from the screen twice per step. ``LastWithoutObservation`` skips the
dropped one; the observations, rewards and ends are the same (``tests/test_tasks.py``), and ``make_vec_env``'s
pipeline steps 1.29x (pistonball_5) and 1.24x (cooperative pong) as many agents per second
(``benchmarks/profiling/env_step.py``).

Tasks may report team metrics beside the return: ``TeamMetricsWrapper`` adds them to every agent's info after each
step (``info["team_metrics"]``), ``MultiAgentVecEnv`` copies the last step's values into the team episode record, and
``TASK_EPISODE_METRICS`` names the ones the episode logs write as extra ``episodes.csv`` columns (pursuit: the
evaders caught).
"""

from collections.abc import Callable, Mapping
from typing import Any

from pettingzoo.utils.conversions import aec_to_parallel, aec_to_parallel_wrapper
from pettingzoo.utils.env import AECEnv, ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper, BaseWrapper

from sb3_clwpo.common.team_metrics import TEAM_METRICS_KEY

ParallelEnvFactory = Callable[..., ParallelEnv]
# A team metric read off the env after a step: e.g. pursuit's count of caught evaders.
TeamMetric = Callable[[ParallelEnv], float]

# PettingZoo 1.27's butterfly envs only redraw their screen, which is what their observations are cut
# from, when a render mode is set: with the default render_mode=None every observation after reset is
# the same frame. "rgb_array" redraws off-screen (no window) so observations follow the game.
PIXEL_RENDER_MODE = "rgb_array"


class LastWithoutObservation(BaseWrapper):
    """
    An AEC env whose ``last()`` leaves the observation out (``None``), for ``aec_to_parallel`` only.

    The converter reads ``last()`` before stepping each agent and discards its observation; the observations it
    returns come from ``observe`` after the whole team has stepped, so the frame ``last()`` cut was never read.
    """

    def last(self, observe: bool = True) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        return self.env.last(observe=False)


def parallel_from_aec(env: AECEnv) -> ParallelEnv:
    """PettingZoo's ``aec_to_parallel(env)`` without the observation it renders and drops at each agent's step."""
    return aec_to_parallel(LastWithoutObservation(env))


def without_dropped_frames(env: ParallelEnv) -> ParallelEnv:
    """
    ``env`` itself, or, where it is PettingZoo's ``aec_to_parallel`` converter, the same converter without the
    observation it computes and drops at each agent's step.

    SuperSuit's observation wrappers (``color_reduction_v0``, ``resize_v1``, ``dtype_v0``) are AEC wrappers, which it
    runs on a ``ParallelEnv`` through that converter: each dropped observation went through the whole chain of them.
    """
    if isinstance(env, aec_to_parallel_wrapper) and not isinstance(env.aec_env, LastWithoutObservation):
        return parallel_from_aec(env.aec_env)
    return env


class TeamMetricsWrapper(BaseParallelWrapper):
    """
    A ``ParallelEnv`` whose step infos carry team metrics: ``info["team_metrics"] = {name: value}`` for every agent.

    Only ``step`` adds them, never ``reset``: SuperSuit's ``MarkovVectorEnv.step`` resets a finished env at once and
    merges the reset infos over the step infos, so a reset-time count (0) would overwrite the episode's final one.

    :param env: The PettingZoo ``ParallelEnv``
    :param metrics: Each metric's name and the function that reads its value off ``env`` after a step
    """

    def __init__(self, env: ParallelEnv, metrics: Mapping[str, TeamMetric]) -> None:
        super().__init__(env)
        self.metrics = dict(metrics)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        values = {name: read(self.env) for name, read in self.metrics.items()}
        # A dict of its own per agent: SuperSuit writes into each agent's info (its terminal observation).
        agents = dict.fromkeys([*obs, *infos])  # every agent stepped, in the env's order
        infos = {agent: {**infos.get(agent, {}), TEAM_METRICS_KEY: dict(values)} for agent in agents}
        return obs, rewards, terms, truncs, infos


def _pistonball(n_pistons: int) -> ParallelEnvFactory:
    def factory(continuous: bool = False, **kwargs: Any) -> ParallelEnv:
        from pettingzoo.butterfly import pistonball_v6

        # The paper's setting: discrete actions by default and 125 cycles.
        kwargs.setdefault("max_cycles", 125)
        kwargs.setdefault("render_mode", PIXEL_RENDER_MODE)
        return parallel_from_aec(pistonball_v6.env(n_pistons=n_pistons, continuous=continuous, **kwargs))

    return factory


def _cooperative_pong(continuous: bool = False, **kwargs: Any) -> ParallelEnv:
    from pettingzoo.butterfly import cooperative_pong_v6

    _no_continuous("cooperative_pong", continuous)
    kwargs.setdefault("render_mode", PIXEL_RENDER_MODE)
    return parallel_from_aec(cooperative_pong_v6.env(**kwargs))


def _pursuit(continuous: bool = False, **kwargs: Any) -> ParallelEnv:
    _no_continuous("pursuit", continuous)
    # The paper's setting: 6 pursuers, 20 evaders, an evader is caught by 3 pursuers.
    for key, value in {"n_pursuers": 6, "n_evaders": 20, "n_catch": 3}.items():
        kwargs.setdefault(key, value)
    try:
        # PettingZoo 1.28 renamed pursuit_v5 to pursuit_v6 (which only adds `center_box_size`, default: v5's obstacle)
        # and made importing pursuit_v5 raise DeprecatedEnv.
        from pettingzoo.sisl import pursuit_v6 as pursuit
    except ImportError:
        from pettingzoo.sisl import pursuit_v5 as pursuit  # type: ignore[no-redef]
    return TeamMetricsWrapper(parallel_from_aec(pursuit.env(**kwargs)), PURSUIT_METRICS)


def _evaders_caught(env: ParallelEnv) -> int:
    """Evaders caught so far this episode: pursuit's base env marks each caught one in ``evaders_gone``."""
    return int(env.unwrapped.env.evaders_gone.sum())  # type: ignore[attr-defined]


PURSUIT_METRICS: dict[str, TeamMetric] = {"evaders_caught": _evaders_caught}


def _no_continuous(task: str, continuous: bool) -> None:
    if continuous:
        raise ValueError(f"Task {task!r} has only discrete actions; continuous=True is supported for pistonball tasks.")


TASKS: dict[str, ParallelEnvFactory] = {
    "cooperative_pong": _cooperative_pong,
    "pistonball_5": _pistonball(5),
    "pistonball_6": _pistonball(6),
    "pistonball": _pistonball(20),
    "pursuit": _pursuit,
}

# The team metrics of each task that the episode logs write as extra columns, after the standard ones, in this order.
TASK_EPISODE_METRICS: dict[str, tuple[str, ...]] = {"pursuit": tuple(PURSUIT_METRICS)}
