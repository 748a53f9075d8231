"""
``MultiAgentOffPolicyAlgorithm``: the shared base of the package's off-policy multi-agent algorithms.

It is SB3's ``OffPolicyAlgorithm`` over a ``MultiAgentVecEnv`` (``n_copies * n_agents`` flat envs,
flat index ``copy * n_agents + agent``) with what multi-agent learning needs on top:

- what every multi-agent algorithm here shares (``common/multi_agent.py``): the env layout, saved with the model
  and checked on ``load`` / ``set_env``; team episode statistics; an interruptible ``learn``;
- the replay buffer is a ``MultiAgentSequenceReplayBuffer`` (windows of joint steps);
- episodes are counted per copy (team episodes), not once per agent as SB3 would;
- per-index recurrent state is carried between steps and reset on episode start, and ``predict``
  follows sb3-contrib ``RecurrentPPO``'s ``(obs, state, episode_start, deterministic)`` convention;

``num_timesteps`` keeps SB3's meaning: flat env steps, i.e. agent-steps (one team step of a
5-agent copy is 5 timesteps), the unit SB3 PPO with SuperSuit parameter sharing also counts.
"""

from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, RolloutReturn, TrainFreq
from stable_baselines3.common.utils import should_collect_more_steps
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_clwpo.common.buffers import MultiAgentSequenceReplayBuffer
from sb3_clwpo.common.env_checker import check_multi_agent_env, multi_agent_layout
from sb3_clwpo.common.multi_agent import MultiAgentAlgorithmMixin, check_finite, check_learning_rate, check_number, check_range
from sb3_clwpo.common.precision import resolve_mixed_precision
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from sb3_clwpo.common.vec_env import MultiAgentLayout

SelfMultiAgentOffPolicyAlgorithm = TypeVar("SelfMultiAgentOffPolicyAlgorithm", bound="MultiAgentOffPolicyAlgorithm")


def validate_seq_len(seq_len: int, max_episode_steps: int | None) -> None:
    """
    Check that windows of ``seq_len`` rows can come from one episode.

    An episode of ``L`` steps stores ``L + 1`` rows (its terminal observation has its own row).
    """
    if not isinstance(seq_len, int | np.integer) or seq_len < 2:
        raise ValueError(f"seq_len must be an int >= 2 (a window needs at least one transition), got {seq_len!r}.")
    if max_episode_steps is not None and seq_len > max_episode_steps + 1:
        raise ValueError(
            f"seq_len={seq_len} is longer than an episode of this env can provide ({max_episode_steps} steps, "
            f"{max_episode_steps + 1} rows with the terminal observation). Use seq_len <= {max_episode_steps + 1} "
            "or a longer time limit (max_cycles)."
        )


class MultiAgentOffPolicyAlgorithm(MultiAgentAlgorithmMixin, OffPolicyAlgorithm):
    """
    Off-policy algorithm over a ``MultiAgentVecEnv`` (see the module docstring).

    Arguments are those of SB3's ``OffPolicyAlgorithm``, plus:

    :param seq_len: Length ``T`` of the windows sampled from the replay buffer
    :param mixed_precision: bf16 autocast for network passes: ``"auto"`` (on where the device supports
        it), ``True`` or ``False``
    :param update_boost: ``(factor, steps)``: ``factor`` times ``gradient_steps`` right after ``learning_starts``,
        falling linearly to 1x over the next ``steps`` env steps (of all copies at once, as ``train_freq``, so that
        the span is the same number of team steps whatever the team): a high update-to-data ratio while the buffer is
        small and each update's data is new. None: ``gradient_steps`` throughout
    """

    env: VecEnv | None
    replay_buffer: MultiAgentSequenceReplayBuffer  # type: ignore[assignment]
    actor: nn.Module
    critic: nn.Module
    critic_target: nn.Module

    def __init__(
        self,
        policy: Any,
        env: GymEnv | str | None,
        learning_rate: Any,
        *,
        seq_len: int = 2,
        mixed_precision: bool | str = "auto",
        update_boost: tuple[float, int] | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        check_learning_rate(learning_rate, "3e-4")
        if update_boost is not None:
            if not isinstance(update_boost, tuple | list) or len(update_boost) != 2:
                raise ValueError(f"update_boost must be (factor, steps) or None, got {update_boost!r}.")
            check_number("update_boost[0] (factor)", update_boost[0], 1.0)
            check_number("update_boost[1] (steps)", update_boost[1], 1, integer=True, hint=" (env steps of all copies)")
            update_boost = (float(update_boost[0]), int(update_boost[1]))
        self.update_boost = update_boost
        self._update_credit = 0.0
        # SB3 takes these as they come; a float or a string fails much later, inside the buffer or the sampler.
        for name, minimum in (("buffer_size", 1), ("batch_size", 1), ("learning_starts", 0)):
            if name in kwargs:
                check_number(name, kwargs[name], minimum, integer=True)
        for name, hint in (("gamma", "the discount"), ("tau", "the target networks' soft-update rate; 1: copies")):
            if name in kwargs:
                check_range(name, kwargs[name], 0.0, 1.0, hint)
        self.env_layout: MultiAgentLayout | None = None
        if env is not None:
            self.env_layout = multi_agent_layout(env)  # type: ignore[arg-type]
        self.seq_len = seq_len
        self.mixed_precision = mixed_precision
        replay_buffer_kwargs = dict(replay_buffer_kwargs or {})
        if self.env_layout is not None:
            replay_buffer_kwargs.setdefault("n_agents", self.env_layout.n_agents)
        replay_buffer_kwargs.setdefault("seq_len", seq_len)
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            replay_buffer_class=replay_buffer_class or MultiAgentSequenceReplayBuffer,
            replay_buffer_kwargs=replay_buffer_kwargs,
            support_multi_env=True,
            supported_action_spaces=(spaces.Discrete, spaces.Box),
            **kwargs,
        )
        self._last_state: Any = None
        self._learn_callback: BaseCallback | None = None

    # --- layout -------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        if self.env is not None:
            self.env_layout = self._check_layout(self.env)
            # Here rather than in __init__: SB3's load builds the model with the default arguments and restores the
            # saved ones (seq_len among them) before it calls _setup_model.
            validate_seq_len(self.seq_len, check_multi_agent_env(self.env).max_episode_steps)
        if self.env_layout is None:
            raise ValueError("A multi-agent algorithm needs an env (or a saved layout) to build its networks.")
        self.replay_buffer_kwargs["n_agents"] = self.env_layout.n_agents
        self.use_mixed_precision = resolve_mixed_precision(self.mixed_precision, self.device)
        self.policy_kwargs = {**self.policy_kwargs, "n_agents": self.env_layout.n_agents}
        self.policy_kwargs["mixed_precision"] = self.use_mixed_precision
        super()._setup_model()

    def _on_new_episodes(self, reset: bool) -> None:
        if reset:
            self._last_state = None  # the recurrent state starts afresh with the episodes

    # --- rollouts -----------------------------------------------------------------------------
    def learn(
        self: SelfMultiAgentOffPolicyAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMultiAgentOffPolicyAlgorithm:
        """SB3's ``learn``; ``log_interval`` counts team episodes and ``tb_log_name`` defaults to the class name."""
        return self._interruptible(
            lambda: OffPolicyAlgorithm.learn(
                self,
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name or type(self).__name__,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )
        )

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            unscaled_action = np.array([self.action_space.sample() for _ in range(n_envs)])
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            unscaled_action, self._last_state = self.predict(
                self._last_obs,  # type: ignore[arg-type]
                state=self._last_state,
                episode_start=self._last_episode_starts,
                deterministic=False,
            )
        if isinstance(self.action_space, spaces.Box):
            scaled_action = self.policy.scale_action(unscaled_action)
            if action_noise is not None:
                scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
            return self.policy.unscale_action(scaled_action), scaled_action
        return unscaled_action, unscaled_action

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: ActionNoise | None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        """SB3's loop with team-level episode counting (once per copy) and recurrent-state resets."""
        self.policy.set_training_mode(False)
        n_steps, n_episodes = 0, 0
        callback.on_rollout_start()
        while should_collect_more_steps(train_freq, n_steps, n_episodes):
            actions, buffer_actions = self._sample_action(learning_starts, action_noise, env.num_envs)
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += env.num_envs
            n_steps += 1
            callback.update_locals(locals())
            if not callback.on_step():
                return RolloutReturn(n_steps * env.num_envs, n_episodes, continue_training=False)
            self._update_info_buffer(infos, dones)
            self._store_transition(replay_buffer, buffer_actions, new_obs, rewards, dones, infos)  # type: ignore[arg-type]
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._on_step()
            self._last_episode_starts = dones
            finished = int(dones.reshape(-1, self.n_agents)[:, 0].sum())
            for _ in range(finished):
                n_episodes += 1
                self._episode_num += 1
                if action_noise is not None:
                    action_noise.reset()
                if log_interval is not None and self._episode_num % log_interval == 0:
                    self.dump_logs()
        callback.on_rollout_end()
        return RolloutReturn(n_steps * env.num_envs, n_episodes, continue_training=True)

    # --- training -----------------------------------------------------------------------------
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` updates on ``(batch_size, seq_len)`` windows; subclasses define ``_update``."""
        if not self._buffer_ready(self.seq_len):
            return
        self.policy.set_training_mode(True)
        self._update_learning_rate(self._scheduled_optimizers())
        logs: dict[str, list[float]] = {}
        gradient_steps = self._boosted(gradient_steps)
        for _ in range(gradient_steps):
            data = self._sample_windows(batch_size)
            for key, value in self._update(data).items():
                logs.setdefault(key, []).append(value)
            self._n_updates += 1
            self._update_targets()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            self.logger.record(key, float(np.mean(values)))

    def _sample_windows(self, batch_size: int) -> MultiAgentSequenceSamples:
        """``batch_size`` windows of ``seq_len`` rows from the replay buffer."""
        return self.replay_buffer.sample(batch_size, env=self._vec_normalize_env, seq_len=self.seq_len)

    def _boosted(self, gradient_steps: int) -> int:
        """``gradient_steps`` times ``update_boost``'s factor at this step, the fractions carried over to later calls."""
        if self.update_boost is None:
            return gradient_steps
        factor, span = self.update_boost
        # num_timesteps counts agent-steps (n_envs per env step): the span is in env steps of all copies at once.
        done = min(max(self.num_timesteps - self.learning_starts, 0) / (span * self.n_envs), 1.0)
        self._update_credit += gradient_steps * (factor + (1.0 - factor) * done)
        steps = int(self._update_credit)
        self._update_credit -= steps
        return steps

    def _update(self, data: MultiAgentSequenceSamples) -> dict[str, float]:
        """One gradient step on a window batch; returns the values to log (full logger keys)."""
        raise NotImplementedError

    def _scheduled_optimizers(self) -> list[th.optim.Optimizer]:
        """The optimizers whose learning rate follows ``learning_rate`` (a schedule or a constant)."""
        raise NotImplementedError

    def _update_targets(self) -> None:
        """Soft target updates after each gradient step."""
        raise NotImplementedError

    def _step(self, optimizer: th.optim.Optimizer | tuple[th.optim.Optimizer, ...], loss: th.Tensor, name: str) -> None:
        """Check ``loss``, then one step of each optimizer on its gradient (one backward pass for all of them)."""
        check_finite({name: loss})
        optimizers = optimizer if isinstance(optimizer, tuple) else (optimizer,)
        for each in optimizers:
            each.zero_grad()
        loss.backward()
        for each in optimizers:
            each.step()

    # The soft actor-critic algorithms' policies all have actor / critic / critic_target.
    def _create_aliases(self) -> None:
        policy: Any = self.policy
        self.actor, self.critic, self.critic_target = policy.actor, policy.critic, policy.critic_target

    # --- helpers for subclasses ---------------------------------------------------------------
    def _buffer_ready(self, seq_len: int) -> bool:
        """
        Whether the buffer can give a batch. A model loaded without its replay buffer is past
        ``learning_starts`` with an empty buffer: skip updates until it holds a window, instead of failing.
        """
        if self.replay_buffer.can_sample(seq_len):
            return True
        if self.verbose >= 1:
            print(f"Skipping update: the replay buffer holds no window of {seq_len} rows yet.")
        return False

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_last_state", "_learn_callback", "actor", "critic", "critic_target"]
