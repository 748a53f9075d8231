"""
The task registry: ``TASKS`` maps each name to a factory of its PettingZoo ``ParallelEnv`` (the paper's settings).

Butterfly envs are built with ``render_mode="rgb_array"``: PettingZoo 1.27-1.28 only redraws the screen their
observations are cut from when a render mode is set.
"""

from collections.abc import Callable
from typing import Any

from pettingzoo.utils.env import ParallelEnv

ParallelEnvFactory = Callable[..., ParallelEnv]

# PettingZoo 1.27's butterfly envs only redraw their screen, which is what their observations are cut
# from, when a render mode is set: with the default render_mode=None every observation after reset is
# the same frame. "rgb_array" redraws off-screen (no window) so observations follow the game.
PIXEL_RENDER_MODE = "rgb_array"


def _pistonball(n_pistons: int) -> ParallelEnvFactory:
    def factory(continuous: bool = False, **kwargs: Any) -> ParallelEnv:
        from pettingzoo.butterfly import pistonball_v6

        # The paper's setting: discrete actions by default and 125 cycles.
        kwargs.setdefault("max_cycles", 125)
        kwargs.setdefault("render_mode", PIXEL_RENDER_MODE)
        return pistonball_v6.parallel_env(n_pistons=n_pistons, continuous=continuous, **kwargs)

    return factory


def _cooperative_pong(continuous: bool = False, **kwargs: Any) -> ParallelEnv:
    from pettingzoo.butterfly import cooperative_pong_v6

    _no_continuous("cooperative_pong", continuous)
    kwargs.setdefault("render_mode", PIXEL_RENDER_MODE)
    return cooperative_pong_v6.parallel_env(**kwargs)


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
    return pursuit.parallel_env(**kwargs)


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
