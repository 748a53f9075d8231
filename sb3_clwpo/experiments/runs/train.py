"""
``train``: one run of an algorithm on a task for a number of team episodes, into its own run folder.

The run folder and its files are described in ``sb3_clwpo.experiments.runs.folders``. A run whose folder has a
``done`` marker is not run again (unless ``overwrite``). A folder without it is a run that was cut off: it
resumes from its last checkpoint (``sb3_clwpo.experiments.runs.checkpoint``, written every ``checkpoint_minutes``
of training) when it has one for the same configuration, and is deleted and started again otherwise. SIGINT
(Ctrl-C) or SIGTERM while it trains writes the checkpoint at the next env step and stops there
(``sb3_clwpo.experiments.runs.stop_request``; ``train`` then raises ``RunStopped``).

Training stops after ``episodes`` team episodes (with several env copies, copies finishing on the same
step can add a few more); the timestep budget given to ``learn`` is never reached.
"""

import contextlib
import importlib.util
import inspect
import platform
import shlex
import shutil
import sys
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import stable_baselines3
import torch as th
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv

import sb3_clwpo
from sb3_clwpo.common.callbacks import StopTrainingOnTeamEpisodes, TeamEpisodeLogger
from sb3_clwpo.common.env_util import make_vec_env
from sb3_clwpo.common.evaluation import TeamEvalCallback, evaluate_team_policy
from sb3_clwpo.common.tasks import TASK_EPISODE_METRICS, TASKS
from sb3_clwpo.experiments.runs import checkpoint, folders
from sb3_clwpo.experiments.runs.config import parse_overrides, resolve_hyperparams, split_hyperparams
from sb3_clwpo.experiments.runs.parameter_sharing import SharedPolicyEpisodeLogger, make_parameter_sharing_env
from sb3_clwpo.experiments.runs.progress import EpisodeProgressBar
from sb3_clwpo.experiments.runs.registry import AlgoSpec, get_spec
from sb3_clwpo.experiments.runs.stop_request import RunStopped, checkpoint_on_stop_signals

# ``learn`` needs a timestep budget; the episode callback ends training long before this one.
UNREACHABLE_TIMESTEPS = 10**12
# The evaluation env is seeded apart from the training copies.
EVAL_SEED_OFFSET = 10_000


class ConfigurationError(ValueError):
    """A run's settings are wrong: raised before training starts, so the CLI prints it as a usage error."""


@contextlib.contextmanager
def refused_settings(algo: str, task: str) -> Iterator[None]:
    """Turn the ``ValueError`` or ``TypeError`` with which a parser, an env or a constructor refuses the run's settings
    into a ``ConfigurationError`` naming the run (the cause stays chained)."""
    try:
        yield
    except ConfigurationError:
        raise
    except (TypeError, ValueError) as error:
        raise ConfigurationError(f"{algo} on {task}: {error}") from error


def check_algo_kwargs(spec: AlgoSpec, algo_kwargs: Mapping[str, Any]) -> None:
    """Name unknown hyperparameters before building anything (instead of a constructor ``TypeError``)."""
    parameters = inspect.signature(spec.load_class().__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    unknown = sorted(set(algo_kwargs) - set(parameters) - {"policy"})
    if unknown:
        raise ConfigurationError(
            f"Unknown hyperparameters {unknown} for {spec.algo_class}. Env settings go in the `env` section "
            "(or as env.<key>:value), evaluation settings in `eval`."
        )


def _prepare_folder(path: Path, overwrite: bool) -> bool:
    """Empty the run folder; False when the run is finished and must be kept."""
    if folders.is_finished(path) and not overwrite:
        return False
    if path.exists():
        if not folders.is_finished(path):
            print(f"{path} holds a run that was cut off; deleting it and starting again.", file=sys.stderr)
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return True


def _resumable(path: Path, config: Mapping[str, Any], overwrite: bool) -> checkpoint.CheckpointState | None:
    """The checkpoint of a cut-off run of this very configuration (algorithm, task, seed, episodes, hyperparameters)."""
    if overwrite or folders.is_finished(path) or not (path / folders.CONFIG).exists():
        return None
    state = checkpoint.load_checkpoint(path)
    if state is None:
        return None
    saved = yaml.safe_load((path / folders.CONFIG).read_text())
    keys = ("algo", "task", "seed", "episodes", "hyperparams")
    if any(saved.get(key) != config[key] for key in keys):
        print(f"{path} holds a checkpoint of another configuration: it is not resumed.", file=sys.stderr)
        return None
    return state


def _final_evaluation(callback: TeamEvalCallback, model: BaseAlgorithm) -> None:
    """Evaluate the final model, so that every run has an ``evaluations.npz`` ending at its last timestep."""
    if callback.evaluations_timesteps and callback.evaluations_timesteps[-1] == model.num_timesteps:
        return
    returns, lengths = evaluate_team_policy(model, callback.eval_env, callback.n_eval_episodes, callback.deterministic)
    callback.evaluations_timesteps.append(model.num_timesteps)
    callback.evaluations_results.append(list(returns))
    callback.evaluations_length.append(list(lengths))
    assert callback.log_path is not None
    np.savez(
        callback.log_path,
        timesteps=callback.evaluations_timesteps,
        results=callback.evaluations_results,
        ep_lengths=callback.evaluations_length,
    )


def effective_settings(model: BaseAlgorithm) -> dict[str, Any]:
    """
    Every constructor argument of ``model`` as the model holds it after construction, defaults included,
    so that ``config.yml`` records the whole configuration and not only what the yml file overrode.
    Values YAML cannot hold (schedules, classes) are written as their ``repr``.
    """
    skipped = {"self", "policy", "env", "_init_setup_model", "verbose", "device"}
    settings: dict[str, Any] = {}
    for name in inspect.signature(type(model).__init__).parameters:
        if name in skipped or not hasattr(model, name):
            continue
        value = getattr(model, name)
        try:
            yaml.safe_dump(value)
        except yaml.YAMLError:
            value = repr(value)
        settings[name] = value
    return settings


def _logger_formats() -> list[str]:
    # tensorboard is in the `experiments` extra; without it the run still logs SB3's progress.csv.
    if importlib.util.find_spec("tensorboard") is not None:
        return ["csv", "tensorboard"]
    warnings.warn("tensorboard is not installed: the run's tb/ folder gets SB3's progress.csv only.")
    return ["csv"]


def train(
    algo: str,
    task: str,
    seed: int = 0,
    episodes: int = 1000,
    hyperparams: Mapping[str, Any] | Sequence[str] | None = None,
    log_folder: str | Path = "logs",
    progress_bar: bool | None = None,
    overwrite: bool = False,
    verbose: int = 0,
    checkpoint_minutes: float = 15.0,
) -> Path:
    """
    Train ``algo`` on ``task`` for ``episodes`` team episodes and write its run folder (see the module docstring).

    :param algo: A registry name (``sb3_clwpo.experiments.runs.registry.ALGOS``)
    :param task: A task name of ``sb3_clwpo.common.tasks.TASKS``
    :param seed: Seed of the model and the training env (the evaluation env gets ``seed + 10000``)
    :param episodes: Team episodes to train for
    :param hyperparams: Overrides of the hyperparameter file: a mapping, or ``key:value`` strings
    :param log_folder: Root of the run folders
    :param progress_bar: Show an episode progress bar (None: when stderr is a terminal)
    :param overwrite: Train again even if the run is finished
    :param verbose: SB3 verbosity of the model (1: SB3's log table on stdout too)
    :param checkpoint_minutes: Write the run's checkpoint every this many minutes of training, so that a run cut off
        resumes from it (0: no checkpoints; a cut-off run then starts again)
    :return: The run folder
    :raises RunStopped: When SIGINT or SIGTERM stopped training, after writing the checkpoint
        (training resumes from it when ``train`` runs again)
    """
    if episodes < 1:
        raise ConfigurationError(f"episodes must be >= 1, got {episodes}.")
    if checkpoint_minutes < 0:
        raise ConfigurationError(f"checkpoint_minutes must be >= 0 (0: no checkpoints), got {checkpoint_minutes}.")
    if task not in TASKS:
        raise ConfigurationError(f"Unknown task {task!r}. Known tasks: {sorted(TASKS)}.")
    spec = get_spec(algo)
    with refused_settings(algo, task):
        if hyperparams is None:
            overrides: dict[str, Any] = {}
        elif isinstance(hyperparams, Mapping):
            overrides = dict(hyperparams)
        else:
            overrides = parse_overrides(hyperparams)
        resolved = resolve_hyperparams(algo, task, overrides)
        env_kwargs, eval_kwargs, algo_kwargs = split_hyperparams(resolved)
        check_algo_kwargs(spec, algo_kwargs)

    path = folders.run_dir(log_folder, algo, task, seed)
    config: dict[str, Any] = {
        "algo": algo,
        "task": task,
        "seed": seed,
        "episodes": episodes,
        "hyperparams": resolved,
        "versions": {
            "sb3_clwpo": str(sb3_clwpo.__version__),
            "stable_baselines3": str(stable_baselines3.__version__),
            "torch": str(th.__version__),
            "python": platform.python_version(),
        },
    }
    state = _resumable(path, config, overwrite)
    if state is None:
        if not _prepare_folder(path, overwrite):
            print(f"{path} is finished; skipping it (pass --overwrite to train again).")
            return path
        (path / folders.CONFIG).write_text(yaml.safe_dump(config, sort_keys=False))
        command = folders.train_command(algo, task, seed, episodes, log_folder, overrides)
        (path / folders.COMMAND).write_text(shlex.join(command) + "\n")
        resumes = 0
    else:
        resumes = state.resumes + 1
        print(f"{path}: resuming from its checkpoint at episode {state.episodes} ({state.timesteps} steps).", file=sys.stderr)
        checkpoint.truncate_episode_log(path / folders.EPISODES, state.episodes)
        checkpoint.restore_progress(path)
        checkpoint.set_aside_progress(path / folders.TENSORBOARD, state.resumes, state.timesteps)
    run_seed = checkpoint.resumed_seed(seed, resumes)

    eval_env_kwargs = {key: value for key, value in env_kwargs.items() if key not in ("n_envs", "num_cpus")}
    csv_path = str(path / folders.EPISODES)
    # The task's team metrics (pursuit: evaders caught) as extra episodes.csv columns, after the standard five.
    metric_fields = TASK_EPISODE_METRICS.get(task, ())
    env: VecEnv | None = None
    eval_env: VecEnv | None = None
    try:
        with refused_settings(algo, task):
            eval_env = make_vec_env(task, n_envs=1, seed=seed + EVAL_SEED_OFFSET, **eval_env_kwargs)
        counter: SharedPolicyEpisodeLogger | TeamEpisodeLogger
        callbacks: list[BaseCallback]
        if spec.parameter_sharing:
            with refused_settings(algo, task):
                env, n_agents = make_parameter_sharing_env(task, seed=run_seed, **env_kwargs)
            counter = SharedPolicyEpisodeLogger(csv_path, n_agents, max_episodes=episodes, extra_fields=metric_fields)
            callbacks = [counter]
        else:
            with refused_settings(algo, task):
                env = make_vec_env(task, seed=run_seed, **env_kwargs)
            counter = TeamEpisodeLogger(csv_path, max_episodes=episodes, extra_fields=metric_fields)
            stop = StopTrainingOnTeamEpisodes(episodes)
            callbacks = [counter, stop]
        if state is None:
            with refused_settings(algo, task):
                model = spec.make_model(env, algo_kwargs, seed=seed, verbose=verbose)
            config["effective_settings"] = effective_settings(model)
            (path / folders.CONFIG).write_text(yaml.safe_dump(config, sort_keys=False))
        else:
            model = checkpoint.restore_model(spec.load_class(), path, env, run_seed)
            # The callbacks count on from the checkpoint (the logger's wall-clock column included).
            counter.n_episodes, counter.clock.elapsed_seconds = state.episodes, state.wall_seconds
            if not spec.parameter_sharing:
                stop.n_episodes = state.episodes
        formats = (["stdout"] if verbose >= 1 else []) + _logger_formats()
        model.set_logger(configure(str(path / folders.TENSORBOARD), formats))
        eval_callback = TeamEvalCallback(eval_env, log_path=str(path), verbose=0, **eval_kwargs)
        if state is not None:
            checkpoint.restore_evaluations(eval_callback, state)
        callbacks.append(eval_callback)
        run_checkpoint = None
        if checkpoint_minutes > 0:
            run_checkpoint = checkpoint.RunCheckpoint(path, counter, eval_callback, 60.0 * checkpoint_minutes, resumes)
            callbacks.append(run_checkpoint)
        if sys.stderr.isatty() if progress_bar is None else progress_bar:
            callbacks.append(EpisodeProgressBar(counter, episodes, description=f"{algo} {task} seed {seed}"))
        with checkpoint_on_stop_signals(run_checkpoint), warnings.catch_warnings():
            # SB3 warns when the training and evaluation envs differ in type, which the parameter-sharing
            # reference does by design (SuperSuit's vec env vs MultiAgentVecEnv, same observations).
            warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
            model.learn(UNREACHABLE_TIMESTEPS, callback=CallbackList(callbacks), reset_num_timesteps=state is None)
        if run_checkpoint is not None and run_checkpoint.stop_signal is not None and counter.n_episodes < episodes:
            raise RunStopped(path, run_checkpoint.stop_signal, counter.n_episodes)
        if counter.n_episodes < episodes:
            raise RuntimeError(
                f"Training ended after {counter.n_episodes} of {episodes} episodes; the run is not marked done."
            )
        # The episode loggers keep the elapsed training time (all parts of a resumed run) when training ends.
        wall_seconds = counter.clock.elapsed_seconds
        _final_evaluation(eval_callback, model)
        model.save(str(path / folders.MODEL))
    finally:
        for vec_env in (env, eval_env):
            if vec_env is not None:
                vec_env.close()
    checkpoint.merge_progress(path / folders.TENSORBOARD)
    for name in checkpoint.FOLDERS:
        shutil.rmtree(path / name, ignore_errors=True)
    summary = {
        "episodes": counter.n_episodes,
        "env_steps": int(model.num_timesteps),
        "wall_seconds": round(wall_seconds, 1),
        "resumes": resumes,
    }
    # Written last: its presence is what marks the run finished.
    (path / folders.DONE).write_text(yaml.safe_dump(summary, sort_keys=False))
    print(
        f"{algo} on {task}, seed {seed}: {summary['episodes']} episodes, {summary['env_steps']} env steps, "
        f"{summary['wall_seconds']} s -> {path}"
    )
    return path
