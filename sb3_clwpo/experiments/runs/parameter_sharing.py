"""
SB3 single-agent algorithms with parameter sharing on SuperSuit's pipeline: the outside reference (``ppo``).

The env is the one SB3 users build for PettingZoo: ``color_reduction_v0`` / ``resize_v1`` / ``dtype_v0`` /
``frame_stack_v1`` -> ``pettingzoo_env_to_vec_env_v1`` -> ``concat_vec_envs_v1(base_class="stable_baselines3")``
-> ``VecMonitor``. One policy acts for every agent; the flat index is ``copy * n_agents + agent``, as in
``MultiAgentVecEnv``, and the observations are the same frames as ``make_vec_env``'s with the same
settings, so ``TeamEvalCallback`` can evaluate the model on a ``MultiAgentVecEnv``.

Pixel tasks (pistonball*, cooperative_pong) go to SB3's ``CnnPolicy``, which transposes the frames to channels-first
itself (``VecTransposeImage``). Other ``Box`` observations (pursuit's 7x7x3 grid) are no image: as in
``make_vec_env``, they are neither reduced to gray nor resized (only cast to float32), the frames are stacked on the
last axis all the same, and SB3's ``MlpPolicy`` flattens them (``policy: MlpPolicy`` in ``hyperparams/ppo.yml``).

Four pieces are added, and nothing else changes:

- ``without_dropped_frames``: SuperSuit runs its observation wrappers through PettingZoo's ``aec_to_parallel``,
  which computed each agent's frame twice per step and dropped one; the frames are the same, at make_vec_env's
  speed (``common/tasks.py``);
- ``SeededSuperSuitVecEnv``: SuperSuit's SB3 wrapper has no ``seed`` (``PPO(seed=...)`` raises
  ``AttributeError``) and resets without one; this wrapper passes the seed to the next reset;
- ``VecChannelFirst``: SB3 transposes images only; this wrapper gives non-image grids the channels-first layout
  of ``MultiAgentVecEnv`` (the evaluation env), which a policy trained on another layout would refuse;
- ``SharedPolicyEpisodeLogger``: ``VecMonitor`` reports one episode per agent, so this callback rebuilds
  team episodes from the step's ``rewards`` and ``dones`` and writes the CSV of ``TeamEpisodeLogger`` (with the
  task's team metrics, read from the finished copy's first agent's info).
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import supersuit as ss
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_clwpo.common.callbacks import EpisodeLog, TrainingClock
from sb3_clwpo.common.env_checker import is_image_space
from sb3_clwpo.common.tasks import TASKS, without_dropped_frames
from sb3_clwpo.common.team_metrics import numeric_team_metrics
from sb3_clwpo.common.vec_env import channel_first_space

# The smallest frame SB3's CnnPolicy (NatureCNN: 8x8 stride 4, 4x4 stride 2, 3x3 convolutions) leaves a pixel of.
MIN_CNN_FRAME = 36


class SeededSuperSuitVecEnv(VecEnvWrapper):
    """
    SuperSuit's SB3 vec env with a working ``seed``: the seed is kept and given to the next ``reset``,
    where copy ``c`` gets ``seed + c`` (SuperSuit's ``ConcatVecEnv`` does that with a seeded reset).

    :param venv: The ``SB3VecEnvWrapper`` returned by ``concat_vec_envs_v1(..., base_class="stable_baselines3")``
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self._next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._next_seed = seed
        return [None if seed is None else seed + index for index in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        if self._next_seed is None:
            return self.venv.reset()
        # The gymnasium-level ConcatVecEnv below SuperSuit's SB3 wrapper takes the seed.
        inner: Any = self.venv
        obs, infos = inner.venv.reset(seed=self._next_seed)
        self._next_seed = None
        self.reset_infos = list(infos)
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        # SuperSuit's wrapper asks its gymnasium vector env for `render_mode`, which does not answer
        # (SB3 then warns on every wrapper); the wrapper holds the value itself.
        if attr_name == "render_mode":
            return [self.venv.render_mode for _ in self._get_indices(indices)]
        return self.venv.get_attr(attr_name, indices)


class VecChannelFirst(VecEnvWrapper):
    """
    ``(H, W, C)`` observations of a non-image grid as ``(C, H, W)``, the layout ``MultiAgentVecEnv`` gives them in
    (``common/vec_env.py``), so that the model evaluates on ``TeamEvalCallback``'s env: SB3 only transposes images,
    and a flattened grid in the other layout has the same cells in another order. The ``terminal_observation`` of the
    infos is transposed too (PPO bootstraps truncated episodes from it).

    :param venv: A vec env with 3-d ``Box`` observations, channels last
    """

    def __init__(self, venv: VecEnv) -> None:
        space = venv.observation_space
        if not (isinstance(space, spaces.Box) and len(space.shape) == 3):
            raise ValueError(f"VecChannelFirst needs 3-d Box observations (H, W, C), got {space}.")
        # The same space MultiAgentVecEnv builds, so that SB3's check of the evaluation env's space passes.
        super().__init__(venv, observation_space=channel_first_space(space))

    @staticmethod
    def _transpose(obs: VecEnvObs) -> np.ndarray:
        # Counted from the end: the (n_envs, H, W, C) batches and a single (H, W, C) terminal observation alike.
        assert isinstance(obs, np.ndarray)
        return np.ascontiguousarray(np.moveaxis(obs, -1, -3))

    def reset(self) -> VecEnvObs:
        return self._transpose(self.venv.reset())

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = self._transpose(info["terminal_observation"])
        return self._transpose(obs), rewards, dones, infos


def _preprocess(env: ParallelEnv, task: str, image_size: int, grayscale: bool, frame_stack: int) -> ParallelEnv:
    """SuperSuit's observation wrappers for ``make_parameter_sharing_env`` (its argument checks included)."""
    space = env.observation_space(env.possible_agents[0])
    if is_image_space(space):
        if image_size < MIN_CNN_FRAME:
            raise ValueError(
                f"image_size={image_size}: the frames of task {task!r} would be {image_size}x{image_size}, smaller than the "
                f"{MIN_CNN_FRAME}x{MIN_CNN_FRAME} SB3's CnnPolicy needs; pass image_size >= {MIN_CNN_FRAME} "
                "(env: image_size in hyperparams/ppo.yml)."
            )
        if grayscale and space.shape[-1] == 3:
            env = ss.color_reduction_v0(env, "full")
        env = ss.resize_v1(env, image_size, image_size)
        env = ss.dtype_v0(env, np.uint8)
    elif isinstance(space, spaces.Box):
        # Not an image (pursuit's grid): kept at its size and colours, in float32, as make_vec_env keeps it.
        if space.dtype != np.float32:
            env = ss.dtype_v0(env, np.float32)
    else:
        raise ValueError(
            f"Task {task!r} has {space} observations, which the parameter-sharing reference cannot feed to one SB3 "
            "policy: it takes Box observations, pixel frames for CnnPolicy or grids and vectors for MlpPolicy. Make "
            "the task's factory return Box observations (e.g. gymnasium.spaces.flatten) and use policy: MlpPolicy "
            "in hyperparams/ppo.yml."
        )
    # The same frames as SuperSuit's converter gives, computed once per step instead of twice (as make_vec_env's
    # pipeline does), so that env speed does not tilt wall-clock comparisons with the package's algorithms.
    env = without_dropped_frames(env)
    # Gray frames are (H, W); SB3's CnnPolicy needs a channel axis, which a 1-frame stack adds.
    if frame_stack > 1 or len(env.observation_space(env.possible_agents[0]).shape) == 2:
        env = ss.frame_stack_v1(env, frame_stack)
    return env


def make_parameter_sharing_env(
    task: str,
    n_envs: int = 1,
    seed: int | None = None,
    image_size: int = 64,
    grayscale: bool = True,
    frame_stack: int = 1,
    **env_kwargs: Any,
) -> tuple[VecEnv, int]:
    """
    ``n_envs`` copies of a task on SuperSuit's parameter-sharing pipeline (see the module docstring).

    :param task: A task name of ``sb3_clwpo.common.tasks.TASKS``
    :param n_envs: Number of copies of the multi-agent env
    :param seed: Seed of the first reset (copy ``c`` gets ``seed + c``)
    :param image_size: Side of the square frames that pixel observations are resized to (at least 36, for
        SB3's CnnPolicy); unused for other observations
    :param grayscale: Reduce RGB frames to one channel (pixel observations only)
    :param frame_stack: Number of stacked frames
    :param env_kwargs: PettingZoo env kwargs (``max_cycles``, ...)
    :return: The vec env and the number of agents per copy
    :raises ValueError: For observations neither pipeline takes (not a ``Box``), or frames smaller than 36x36
    """
    if task not in TASKS:
        raise ValueError(f"Unknown task {task!r}. Known tasks: {sorted(TASKS)}.")
    raw = TASKS[task](**env_kwargs)
    try:
        env = _preprocess(raw, task, image_size, grayscale, frame_stack)
    except ValueError:
        raw.close()
        raise
    space = env.observation_space(env.possible_agents[0])
    n_agents = len(env.possible_agents)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, n_envs, num_cpus=0, base_class="stable_baselines3")
    seeded = SeededSuperSuitVecEnv(venv)
    if seed is not None:
        seeded.seed(seed)
    # Images stay channels-last: SB3 transposes them for CnnPolicy (VecTransposeImage), and only them.
    if is_image_space(space) or len(space.shape) != 3:
        return VecMonitor(seeded), n_agents
    return VecMonitor(VecChannelFirst(seeded)), n_agents


class SharedPolicyEpisodeLogger(BaseCallback):
    """
    Team episodes of a parameter-sharing run: one CSV row per finished copy, with the columns of
    ``TeamEpisodeLogger`` (``team_return`` is the mean over agents of their returns), and a stop after
    ``max_episodes`` of them.

    It reads the step's ``rewards`` and ``dones`` from the algorithm's locals (before SB3 adds the
    bootstrap value of truncated episodes to ``rewards``) and sums them per flat index
    ``copy * n_agents + agent``. SuperSuit ends and resets all agents of a copy together, so a copy's
    episode ends when its agents are done. The ``extra_fields`` team metrics come from the step's ``infos``: the
    env's ``info["team_metrics"]`` of the finished copy's first agent on its done step (SuperSuit merges only reset
    infos over it, which carry no metrics).

    :param path: CSV file to write (its folder is created)
    :param n_agents: Agents per copy
    :param max_episodes: Stop training after this many team episodes (None: never)
    :param verbose: Verbosity
    :param extra_fields: Team metrics to write as extra columns (``TASK_EPISODE_METRICS[task]``); a missing one is NaN
    """

    def __init__(
        self,
        path: str,
        n_agents: int,
        max_episodes: int | None = None,
        verbose: int = 0,
        extra_fields: Sequence[str] = (),
    ) -> None:
        super().__init__(verbose)
        if max_episodes is not None and max_episodes < 1:
            raise ValueError(f"max_episodes must be >= 1 or None, got {max_episodes}.")
        self.path = path
        self.n_agents = n_agents
        self.max_episodes = max_episodes
        self.n_episodes = 0
        self._returns = np.zeros((0, n_agents))
        self._lengths = np.zeros(0, dtype=np.int64)
        self.log = EpisodeLog(path, extra_fields)
        self.clock = TrainingClock()

    def _init_callback(self) -> None:
        n_envs = self.training_env.num_envs
        if n_envs % self.n_agents != 0:
            raise ValueError(f"The training env has {n_envs} envs, not a multiple of n_agents={self.n_agents}.")
        self._returns = np.zeros((n_envs // self.n_agents, self.n_agents))
        self._lengths = np.zeros(n_envs // self.n_agents, dtype=np.int64)

    def _on_training_start(self) -> None:
        self.log.open()  # closed when training ends
        self.clock.start()

    def _team_metrics(self, copy: int | np.integer) -> dict[str, float | int]:
        """The team metrics of a copy that just finished, from its first agent's info (none without ``infos``)."""
        if not self.log.extra_fields:
            return {}  # no extra columns: the infos are not read (and need not be in the locals)
        infos = self.locals.get("infos")
        return numeric_team_metrics(infos[copy * self.n_agents]) if infos else {}

    def _on_step(self) -> bool:
        n_copies = len(self._lengths)
        self._returns += np.asarray(self.locals["rewards"], dtype=np.float64).reshape(n_copies, self.n_agents)
        self._lengths += 1
        dones = np.asarray(self.locals["dones"], dtype=bool).reshape(n_copies, self.n_agents)
        for copy in np.flatnonzero(dones.all(axis=1)):
            # Copies that finish with the last wanted episode are not logged past max_episodes.
            if self.max_episodes is None or self.n_episodes < self.max_episodes:
                self.n_episodes += 1
                team_return = float(self._returns[copy].mean())
                wall = self.clock.elapsed_seconds
                self.log.write(
                    self.n_episodes, self._lengths[copy], team_return, self.num_timesteps, wall, self._team_metrics(copy)
                )
            self._returns[copy] = 0.0
            self._lengths[copy] = 0
        return self.max_episodes is None or self.n_episodes < self.max_episodes

    def _on_training_end(self) -> None:
        self.log.close()
        self.clock.stop()  # a later learn() continues the wall-clock column
