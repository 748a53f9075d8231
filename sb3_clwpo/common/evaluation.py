"""
Team-level evaluation: ``evaluate_team_policy`` and ``TeamEvalCallback``.

SB3's ``evaluate_policy`` / ``EvalCallback`` count one episode per flat env index, i.e. once per
agent, and read per-agent rewards. Here an episode is one copy's team episode, as reported by
``MultiAgentVecEnv`` in ``info["team_episode"]`` (``r``: mean over agents of their returns, ``l``: steps).
"""

import os
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.vec_env import VecEnv, sync_envs_normalization

from sb3_clwpo.common.env_checker import check_multi_agent_env
from sb3_clwpo.common.multi_agent import check_number


def evaluate_team_policy(
    model: Any,
    env: VecEnv,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """
    Run ``n_eval_episodes`` team episodes and return their returns and lengths.

    Episodes are spread evenly over the env copies (as SB3's ``evaluate_policy`` does) so that the
    result does not favour short episodes. Recurrent state is carried and reset per episode.

    :param model: Anything with SB3's ``predict(obs, state, episode_start, deterministic)``
    :param env: A ``MultiAgentVecEnv``, possibly inside SB3 ``VecEnvWrapper``s; it is reset first
    :param n_eval_episodes: Number of team episodes
    :param deterministic: Greedy actions
    :return: ``(returns, lengths)``, arrays of ``n_eval_episodes``
    """
    check_number("n_eval_episodes", n_eval_episodes, 1, integer=True)
    inner = check_multi_agent_env(env)  # the layout; the steps go through env's own wrappers (e.g. VecNormalize)
    n_copies, n_agents = inner.n_copies, inner.n_agents
    targets = np.array([(n_eval_episodes + c) // n_copies for c in range(n_copies)], dtype=int)
    counts = np.zeros(n_copies, dtype=int)
    returns: list[float] = []
    lengths: list[int] = []
    obs = env.reset()
    state = None
    episode_starts = np.ones(env.num_envs, dtype=bool)
    while (counts < targets).any():
        actions, state = model.predict(obs, state=state, episode_start=episode_starts, deterministic=deterministic)
        obs, _, dones, infos = env.step(actions)
        episode_starts = dones
        for copy in np.flatnonzero(dones.reshape(n_copies, n_agents)[:, 0]):
            if counts[copy] < targets[copy]:
                episode = infos[copy * n_agents]["team_episode"]
                returns.append(float(episode["r"]))
                lengths.append(int(episode["l"]))
                counts[copy] += 1
    return np.array(returns), np.array(lengths)


class TeamEvalCallback(EvalCallback):
    """
    SB3's ``EvalCallback`` on team episodes: evaluates every ``eval_freq`` training calls on a separate
    env, logs ``eval/mean_reward`` and ``eval/mean_ep_length``, writes ``evaluations.npz`` (``timesteps``,
    ``results``: team returns, ``ep_lengths``) and saves ``best_model.zip`` on a new best mean return.

    :param eval_env: A ``MultiAgentVecEnv`` (possibly inside SB3 ``VecEnvWrapper``s, as the training env) used only
        for evaluation
    :param callback_on_new_best: Callback triggered on a new best model
    :param callback_after_eval: Callback triggered after every evaluation
    :param n_eval_episodes: Team episodes per evaluation
    :param eval_freq: Evaluate every ``eval_freq`` calls of the callback (env steps of all copies)
    :param log_path: Folder of ``evaluations.npz`` (None: not written)
    :param best_model_save_path: Folder of ``best_model.zip`` (None: not saved)
    :param deterministic: Greedy actions during evaluation
    :param verbose: Verbosity
    """

    def __init__(
        self,
        eval_env: VecEnv,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        n_eval_episodes: int = 5,
        eval_freq: int = 10_000,
        log_path: str | None = None,
        best_model_save_path: str | None = None,
        deterministic: bool = True,
        verbose: int = 1,
    ) -> None:
        check_multi_agent_env(eval_env)
        super().__init__(
            eval_env,
            callback_on_new_best=callback_on_new_best,
            callback_after_eval=callback_after_eval,
            n_eval_episodes=n_eval_episodes,
            eval_freq=eval_freq,
            log_path=log_path,
            best_model_save_path=best_model_save_path,
            deterministic=deterministic,
            verbose=verbose,
            warn=False,
        )

    def _init_callback(self) -> None:
        super()._init_callback()
        # An eval env of another task or image size would otherwise fail at the first evaluation, inside predict.
        check_layout = getattr(self.model, "_check_layout", None)
        if check_layout is not None:
            check_layout(self.eval_env, "eval_env")

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        # As SB3's EvalCallback: a VecNormalize around the eval env takes the training env's statistics.
        # Its error, when the two are not wrapped the same way, says so.
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        returns, lengths = evaluate_team_policy(self.model, self.eval_env, self.n_eval_episodes, self.deterministic)
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(list(returns))
        self.evaluations_length.append(list(lengths))
        if self.log_path is not None:
            np.savez(
                self.log_path,
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
            )
        mean_reward, mean_length = float(np.mean(returns)), float(np.mean(lengths))
        self.last_mean_reward = mean_reward
        if self.verbose >= 1:
            print(
                f"Eval num_timesteps={self.num_timesteps}, team return={mean_reward:.2f} +/- {np.std(returns):.2f}, "
                f"episode length={mean_length:.1f} +/- {np.std(lengths):.1f}"
            )
        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/mean_ep_length", mean_length)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        continue_training = True
        if mean_reward > self.best_mean_reward:
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_mean_reward = mean_reward
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training
