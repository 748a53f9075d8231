"""
What the figure commands (``attention``, ``actions``, ``video``) share: loading a run folder and playing one
deterministic evaluation episode on the run's env, with the full game render and game state at every step.

``play`` yields one ``Moment`` per state of the episode, the terminal state included: SuperSuit resets a finished
copy inside ``step``, so what ``MultiAgentVecEnv.step`` returns (and what ``render`` shows) after the last step
is already the next episode's first state. ``play`` therefore looks at the game from inside that step, through
``_StepTap``, which stands in for the copy's ``ParallelEnv`` for the length of the episode.
"""

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_clwpo.common.vec_env import MultiAgentVecEnv
from sb3_clwpo.experiments.probe.probe import SUPPORTED_CLASSES, algos_of, load_finished_run, probe_env
from sb3_clwpo.experiments.runs.config import ENV_SECTION

# CLWPO and MASAC (probe's classes), MAPPO, MAMBA and the parameter-sharing PPO reference: all of them act on a
# MultiAgentVecEnv (PPO is evaluated on one during training) and have CNN encoders.
PPO_CLASS = "stable_baselines3:PPO"
FIGURE_CLASSES = (*SUPPORTED_CLASSES, "sb3_clwpo:MAPPO", "sb3_clwpo:MAMBA", PPO_CLASS)
FIGURE_NAMES = "CLWPO, MASAC, MAPPO, MAMBA and PPO"
RENDER_MODE = "rgb_array"

StateReadout = Callable[[MultiAgentVecEnv], Any]


class Moment(NamedTuple):
    """State ``s_t`` of one played episode, what the team did on it and what followed."""

    step: int  # t: team steps taken before this state
    obs: np.ndarray  # (n, *obs_shape) the observations o_t (the terminal observations at the end)
    frame: np.ndarray | None  # (H, W, 3) uint8 full game render of s_t; None when not rendering
    state: Any  # read_state(env) at s_t; None without a reader
    actions: np.ndarray | None  # (n,) or (n, A) the actions chosen on o_t; None at the last moment
    reward: float | None  # team reward r_{t+1} after those actions (mean over agents); None at the last moment
    team_return: float  # r_1 + ... + r_t, the team return before this state (the episode's return at its end)
    end: str | None  # at the last moment: "terminated" (by the game), "truncated" (time limit) or "cut" (max_steps)


def figure_algos() -> list[str]:
    """Registry names whose runs the figure commands read."""
    return algos_of(FIGURE_CLASSES)


def load_figure_run(run_folder: str | Path, command: str, device: str = "cpu") -> tuple[dict[str, Any], BaseAlgorithm]:
    """``config.yml`` and the final model of a finished run folder of one of ``FIGURE_CLASSES`` (``load_finished_run``)."""
    return load_finished_run(run_folder, command, FIGURE_CLASSES, FIGURE_NAMES, device)


def figure_env(config: Mapping[str, Any], seed: int, render: bool = False) -> MultiAgentVecEnv:
    """
    One in-process copy of the run's task (``probe_env``); ``render`` asks for ``rgb_array`` frames, which the
    butterfly tasks have anyway (``common/tasks.py``) and pursuit only when asked.
    """
    if render:
        hyperparams = dict(config.get("hyperparams") or {})
        hyperparams[ENV_SECTION] = {**(hyperparams.get(ENV_SECTION) or {}), "render_mode": RENDER_MODE}
        config = {**config, "hyperparams": hyperparams}
    return probe_env(config, seed)


class _StepTap:
    """
    Stands in for copy 0's ``ParallelEnv`` under SuperSuit's ``MarkovVectorEnv`` and calls ``look(env)`` right
    after each of its steps and resets, before SuperSuit's reset of a finished copy replaces the terminal state.
    Everything else goes to the env itself (also ``probe.state.find_game``'s walk, through ``.env``).
    """

    def __init__(self, env: Any, look: Callable[[Any], Any]) -> None:
        self.env, self._look = env, look
        self.after_step: Any = None
        self.after_reset: Any = None

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        result = self.env.reset(*args, **kwargs)
        self.after_reset = self._look(self.env)
        return result

    def step(self, actions: Any) -> Any:
        result = self.env.step(actions)
        self.after_step = self._look(self.env)
        return result

    def __getattr__(self, name: str) -> Any:
        if name == "env":  # not set yet: no recursion through __getattr__
            raise AttributeError(name)
        return getattr(self.env, name)


@contextmanager
def _tapped(env: MultiAgentVecEnv, look: Callable[[Any], Any]) -> Iterator[_StepTap]:
    """``_StepTap`` on copy 0 of ``env`` while the block runs."""
    vec_envs = getattr(env.venv, "vec_envs", None)
    if vec_envs is None:
        raise ValueError("The figure commands play on an env whose copies run in this process; build it with num_cpus=0.")
    markov = vec_envs[0]
    tap = _StepTap(markov.par_env, look)
    markov.par_env = tap
    try:
        yield tap
    finally:
        markov.par_env = tap.env


def play(
    model: BaseAlgorithm,
    env: MultiAgentVecEnv,
    seed: int,
    max_steps: int | None = None,
    render: bool = True,
    read_state: StateReadout | None = None,
) -> Iterator[Moment]:
    """
    One deterministic episode of ``model`` on copy 0 of ``env`` (reset with ``seed``, so that playing again with the
    same seed plays the same episode): the moments ``t = 0, 1, ..., T`` with ``T`` the episode's length, or
    ``max_steps`` when the episode is longer.

    :param model: A loaded model (``predict`` with recurrent state and ``episode_start``, as in evaluation)
    :param env: A one-copy, in-process env (``figure_env``)
    :param seed: Seed of the episode's reset
    :param max_steps: Stop after this many team steps (None: at the episode's end)
    :param render: Keep the full game render of every state
    :param read_state: Read something of the game (``env -> value``) at every state
    """
    if env.n_copies != 1:
        raise ValueError(f"play needs a one-copy env (figure_env), got {env.n_copies} copies.")

    def look(inner: Any) -> tuple[np.ndarray | None, Any]:
        frame = inner.render() if render else None
        if render and frame is None:
            raise ValueError(f"Task {env.task!r} rendered no frame; the figure commands need its rgb_array rendering.")
        return frame, read_state(env) if read_state is not None else None

    with _tapped(env, look) as tap:
        obs = np.asarray(env.reset(seed=seed))
        frame, state = tap.after_reset
        recurrent, start, total, step = None, np.ones(env.num_envs, dtype=bool), 0.0, 0
        while max_steps is None or step < max_steps:
            # CLWPO and MAMBA carry their recurrent state; MASAC, MAPPO and PPO pass it through as None.
            actions, recurrent = model.predict(obs, state=recurrent, episode_start=start, deterministic=True)  # type: ignore[arg-type]
            next_obs, rewards, dones, infos = env.step(actions)
            reward = float(np.mean(rewards))  # the team reward, as MultiAgentVecEnv's team episodes count it
            yield Moment(step, obs, frame, state, np.asarray(actions), reward, total, None)
            total, step = total + reward, step + 1
            frame, state = tap.after_step
            start = dones
            if dones[0]:
                end = "truncated" if infos[0].get("TimeLimit.truncated", False) else "terminated"
                final = np.stack([np.asarray(info["terminal_observation"]) for info in infos])
                yield Moment(step, final, frame, state, None, None, total, end)
                return
            obs = np.asarray(next_obs)
        yield Moment(step, obs, frame, state, None, None, total, "cut")


def run_name(config: Mapping[str, Any]) -> str:
    """``<algo>_<task>_seed_<n>``: figures of several runs can share one ``--out`` folder."""
    return f"{config['algo']}_{config['task']}_seed_{config.get('seed', 0)}"


def output_path(out: str | Path | None, run_folder: str | Path, name: str) -> Path:
    """``out / name`` (``out`` defaults to the run folder), with ``out`` created."""
    folder = Path(out) if out is not None else Path(run_folder)
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name
