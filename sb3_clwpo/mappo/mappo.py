"""MAPPO: PPO with a parameter-shared decentralised actor and a centralised value, over a ``MultiAgentVecEnv``."""

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv

from sb3_clwpo.common.env_checker import multi_agent_layout
from sb3_clwpo.common.multi_agent import MultiAgentAlgorithmMixin, check_finite, check_learning_rate, check_number
from sb3_clwpo.common.precision import resolve_mixed_precision
from sb3_clwpo.common.vec_env import MultiAgentLayout
from sb3_clwpo.mappo.buffers import MultiAgentRolloutBuffer
from sb3_clwpo.mappo.losses import minibatch_losses
from sb3_clwpo.mappo.policies import CnnPolicy, MAPPOPolicy, MlpPolicy

SelfMAPPO = TypeVar("SelfMAPPO", bound="MAPPO")


class MAPPO(MultiAgentAlgorithmMixin, OnPolicyAlgorithm):
    """
    Multi-Agent PPO (MAPPO) with a parameter-shared decentralised actor and a centralised value function.

    Paper: "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games" (Yu et al. 2022,
    https://arxiv.org/abs/2103.01955); reference code: https://github.com/marlbenchmark/on-policy.

    One shared actor acts for every agent from its own observation and one-hot id; one shared value network
    predicts each agent's value from the observations of all agents of its env copy and its id (centralised
    training, decentralised execution; ``mappo/policies.py``). Values are learned on normalised returns
    (``ValueNorm``) and de-normalised for GAE and for bootstrapping at time limits, where the value reads the
    copy's *joint* terminal observation. Agents that have left (``info["active"] = False``) are masked out of every
    loss term (the reference's active masks). Defaults are the reference's (``onpolicy/config.py``) for a
    feed-forward policy: Adam lr 5e-4 and eps 1e-5, 15 epochs of one minibatch, clip 0.2 (ratio and value), entropy
    0.01, value coefficient 1, Huber delta 10, gradient norm 10, gamma 0.99, lambda 0.95, 200 steps. On pixels use
    ``n_steps=128, batch_size=64, n_epochs=4`` (``hyperparams/mappo.yml``): with ``CnnPolicy``'s shared encoder they
    learned pistonball_5 as fast per episode as the reference's settings with separate encoders, in a sixth of the
    time (``docs/experiments.md``, "MAPPO's pixel settings").

    Units: ``n_steps`` counts steps of each env copy, ``batch_size`` counts *joint* steps (one step of one copy,
    all its agents), and ``num_timesteps`` counts agent-steps, as SB3 (one step of a 5-agent copy is 5).

    :param policy: ``"CnnPolicy"``, ``"MlpPolicy"`` or a ``MAPPOPolicy`` subclass
    :param env: A ``MultiAgentVecEnv`` from ``sb3_clwpo.make_vec_env`` (possibly inside SB3 ``VecEnvWrapper``s)
    :param learning_rate: Learning rate of actor and value (constant or schedule of the remaining progress)
    :param n_steps: Steps of each env copy per rollout
    :param batch_size: Joint steps per minibatch; it must divide ``n_steps * n_copies``. None (the reference's
        single minibatch, which the paper recommends): the whole rollout
    :param n_epochs: Passes over the rollout per update (the paper: 15 on easy tasks, 5-10 on hard ones)
    :param gamma: Discount factor
    :param gae_lambda: GAE's lambda
    :param clip_range: Clipping of the probability ratio (constant or schedule)
    :param clip_range_vf: Clipping of the value change, in the normalised value scale (constant, schedule, or None
        for no value clipping)
    :param normalize_advantage: Standardise the advantages over the whole rollout (active agents), as the reference
    :param normalize_value: Learn the value on normalised returns (the paper's value normalisation)
    :param huber_delta: Huber loss threshold of the value error; None: squared error
    :param ent_coef: Entropy bonus coefficient
    :param vf_coef: Value loss coefficient
    :param max_grad_norm: Gradient norm clipping, applied to the actor and the value separately
    :param target_kl: Stop an update's epochs early once the approximate KL exceeds ``1.5 * target_kl`` (None: never)
    :param mixed_precision: bf16 autocast for network passes: ``"auto"`` (on where the device supports it), True, False
    :param rollout_buffer_class: A ``MultiAgentRolloutBuffer`` subclass (default: ``MultiAgentRolloutBuffer``)
    :param rollout_buffer_kwargs: Keyword arguments of the rollout buffer
    :param stats_window_size: Team episodes averaged for ``rollout/`` statistics
    :param tensorboard_log: Tensorboard log folder
    :param policy_kwargs: Keyword arguments of the policy (``features_dim``, ``net_arch``, ``share_agent_params``...)
    :param verbose: 0 none, 1 info, 2 debug
    :param seed: Seed of the random generators (python, numpy, torch, env)
    :param device: Torch device
    :param _init_setup_model: Build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"CnnPolicy": CnnPolicy, "MlpPolicy": MlpPolicy}
    policy: MAPPOPolicy  # type: ignore[assignment]
    rollout_buffer: MultiAgentRolloutBuffer

    def __init__(
        self,
        policy: str | type[MAPPOPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 5e-4,
        n_steps: int = 200,
        batch_size: int | None = None,
        n_epochs: int = 15,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = 0.2,
        normalize_advantage: bool = True,
        normalize_value: bool = True,
        huber_delta: float | None = 10.0,
        ent_coef: float = 0.01,
        vf_coef: float = 1.0,
        max_grad_norm: float = 10.0,
        target_kl: float | None = None,
        mixed_precision: bool | str = "auto",
        rollout_buffer_class: type[MultiAgentRolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_learning_rate(learning_rate, "5e-4")
        counts: dict[str, Any] = {"n_steps": n_steps, "batch_size": batch_size, "n_epochs": n_epochs}
        for name, value in counts.items():
            check_number(name, value, strict=True, integer=True, allow_none=name == "batch_size")
        numbers: dict[str, Any] = {"max_grad_norm": max_grad_norm, "huber_delta": huber_delta, "target_kl": target_kl}
        numbers.update(clip_range=clip_range, clip_range_vf=clip_range_vf)
        for name, value in numbers.items():
            if not callable(value):  # clip ranges may be schedules
                check_number(name, value, strict=True, allow_none=name not in ("max_grad_norm", "clip_range"))
        if not 0.0 < gamma <= 1.0 or not 0.0 <= gae_lambda <= 1.0:
            raise ValueError(f"Need 0 < gamma <= 1 and 0 <= gae_lambda <= 1, got gamma={gamma!r}, gae_lambda={gae_lambda!r}.")
        if rollout_buffer_class is not None and not (
            isinstance(rollout_buffer_class, type) and issubclass(rollout_buffer_class, MultiAgentRolloutBuffer)
        ):
            raise TypeError(
                f"rollout_buffer_class must be MultiAgentRolloutBuffer or a subclass (MAPPO samples joint team steps), "
                f"got {rollout_buffer_class!r}."
            )
        self.env_layout: MultiAgentLayout | None = None
        if env is not None:
            # Before SB3 wraps anything: a clear error for single-agent envs, strings and raw PettingZoo envs.
            self.env_layout = multi_agent_layout(env)  # type: ignore[arg-type]
        self.batch_size = batch_size
        self.n_epochs = n_epochs
        self.clip_range: Any = clip_range
        self.clip_range_vf: Any = clip_range_vf
        self.normalize_advantage = normalize_advantage
        self.normalize_value = normalize_value
        self.huber_delta = huber_delta
        self.target_kl = target_kl
        self.mixed_precision = mixed_precision
        self._last_active: np.ndarray | None = None
        self._learn_callback: BaseCallback | None = None
        super().__init__(
            policy, env, learning_rate, n_steps=n_steps, gamma=gamma, gae_lambda=gae_lambda, ent_coef=ent_coef,  # type: ignore[arg-type]
            vf_coef=vf_coef, max_grad_norm=max_grad_norm, use_sde=False, sde_sample_freq=-1,
            rollout_buffer_class=rollout_buffer_class, rollout_buffer_kwargs=rollout_buffer_kwargs,
            stats_window_size=stats_window_size, tensorboard_log=tensorboard_log, policy_kwargs=policy_kwargs,
            verbose=verbose, seed=seed, device=device, _init_setup_model=False,
            supported_action_spaces=(spaces.Discrete, spaces.Box),
        )  # fmt: skip
        if _init_setup_model:
            self._setup_model()

    # --- layout -------------------------------------------------------------------------------
    @property
    def n_copies(self) -> int:
        return self.n_envs // self.n_agents

    def _check_batch_size(self) -> None:
        n_joint = self.n_steps * self.n_copies
        if self.batch_size is None or n_joint % self.batch_size == 0:
            return
        divisors = [size for size in range(1, min(self.batch_size, n_joint) + 1) if n_joint % size == 0]
        raise ValueError(
            f"batch_size={self.batch_size} (joint steps) must divide n_steps * n_copies = {self.n_steps} * {self.n_copies} "
            f"= {n_joint}, the joint steps of one rollout. Use batch_size={divisors[-1]} (or None for one minibatch), or "
            f"an n_steps that makes n_steps * {self.n_copies} a multiple of {self.batch_size}."
        )

    def _setup_model(self) -> None:
        if self.env is not None:
            self.env_layout = self._check_layout(self.env)
        if self.env_layout is None:
            raise ValueError("MAPPO needs an env (or a saved layout) to build its networks.")
        self._check_batch_size()
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.use_mixed_precision = resolve_mixed_precision(self.mixed_precision, self.device)
        self.policy_kwargs = {**self.policy_kwargs, "n_agents": self.n_agents, "mixed_precision": self.use_mixed_precision}
        buffer_class: Any = self.rollout_buffer_class or MultiAgentRolloutBuffer
        self.rollout_buffer = buffer_class(
            self.n_steps, self.observation_space, self.action_space, device=self.device, gamma=self.gamma,
            gae_lambda=self.gae_lambda, n_envs=self.n_envs, **{**self.rollout_buffer_kwargs, "n_agents": self.n_agents},
        )  # fmt: skip
        self.policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs)  # type: ignore[assignment]
        self.policy = self.policy.to(self.device)
        self.clip_range = FloatSchedule(self.clip_range)
        if self.clip_range_vf is not None:
            self.clip_range_vf = FloatSchedule(self.clip_range_vf)

    def _on_new_episodes(self, reset: bool) -> None:
        if reset or self._last_active is None:
            # Every agent acts from a reset observation (after load or set_env too: the masks are not saved).
            self._last_active = np.ones(self.n_envs, dtype=np.float32)

    # --- rollouts -----------------------------------------------------------------------------
    def learn(
        self: SelfMAPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "MAPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMAPPO:
        """SB3's ``learn`` (``log_interval`` counts rollouts); a ``KeyboardInterrupt`` leaves a model that saves and loads."""
        return self._interruptible(
            lambda: OnPolicyAlgorithm.learn(
                self,
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )
        )

    def _denormalize(self, values: th.Tensor) -> th.Tensor:
        """Value network outputs -> reward units."""
        return self.policy.value_norm.denormalize(values) if self.normalize_value else values

    def _team_values(self, flat_obs: np.ndarray) -> th.Tensor:
        """Centralised values in reward units of flat observations ``(n_envs, ...)``, flat ``(n_envs,)``."""
        with th.no_grad():
            obs = self.policy.group_by_copy(obs_as_tensor(flat_obs, self.device))  # type: ignore[arg-type]
            return self._denormalize(self.policy.predict_values(obs)).reshape(-1)

    def _bootstrap_time_limits(self, rewards: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """
        ``rewards`` plus ``gamma * V(joint terminal observation)`` for the agents of each copy cut off by a time limit.

        SB3's PPO bootstraps each env from its own terminal observation; the centralised value of agent ``i`` needs
        the terminal observations of every agent of its copy, which ``MultiAgentVecEnv`` reports in each agent's info.
        """
        n = self.n_agents
        rewards = np.array(rewards, dtype=np.float32, copy=True)
        cut_off, joint = [], []
        for copy in np.flatnonzero(np.asarray(dones).reshape(-1, n)[:, 0]):
            team = infos[copy * n : (copy + 1) * n]
            terminal = [info.get("terminal_observation") for info in team]
            if team[0].get("TimeLimit.truncated", False) and all(obs is not None for obs in terminal):
                cut_off.append(copy)
                joint.append(np.stack(terminal))  # type: ignore[arg-type]
        if cut_off:
            values = self._team_values(np.concatenate(joint)).cpu().numpy().reshape(len(cut_off), n)
            for copy, value in zip(cut_off, values, strict=True):
                rewards[copy * n : (copy + 1) * n] += self.gamma * value
        return rewards

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: MultiAgentRolloutBuffer,  # type: ignore[override]
        n_rollout_steps: int,
    ) -> bool:
        """SB3's loop, with centralised values, joint time-limit bootstrapping, active masks and team episode counts."""
        assert self._last_obs is not None, "No previous observation was provided"
        assert self._last_active is not None, "learn() sets the active masks"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                actions_tensor, value_preds, log_probs = self.policy(obs_tensor)
            actions = actions_tensor.cpu().numpy()
            new_obs, rewards, dones, infos = env.step(self.policy.env_actions(actions))
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            # Team episodes: all agents of a copy end together, so count each copy once (SB3 would count n_agents).
            self._episode_num += int(np.asarray(dones).reshape(-1, self.n_agents)[:, 0].sum())
            rewards = self._bootstrap_time_limits(rewards, dones, infos)
            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                self._denormalize(value_preds),
                log_probs,
                value_pred=value_preds,
                active=self._last_active,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            # An agent that left acts again from the reset observation of its copy's next episode.
            self._last_active = np.array(
                [bool(info.get("active", True)) or bool(done) for info, done in zip(infos, dones, strict=True)],
                dtype=np.float32,
            )
        last_values = self._team_values(new_obs)  # type: ignore[arg-type]
        rollout_buffer.compute_returns_and_advantage(last_values=last_values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    # --- training -----------------------------------------------------------------------------
    def _advantage_stats(self) -> tuple[float, float]:
        """Mean and std of the rollout's advantages over acting agents (the reference standardises per rollout)."""
        buffer = self.rollout_buffer
        advantages = buffer.advantages[buffer.active > 0]
        if not self.normalize_advantage or advantages.size < 2:
            return 0.0, 1.0
        return float(advantages.mean()), float(advantages.std()) + 1e-5

    def train(self) -> None:
        """``n_epochs`` passes of minibatch updates of actor and value on the rollout just collected."""
        policy, buffer = self.policy, self.rollout_buffer
        policy.set_training_mode(True)
        self._update_learning_rate([policy.actor_optimizer, policy.value_optimizer])
        clip_range = self.clip_range(self._current_progress_remaining)
        clip_range_vf = None if self.clip_range_vf is None else self.clip_range_vf(self._current_progress_remaining)
        active = buffer.active > 0
        if self.normalize_value:
            # Once per rollout, before the epochs, so that every epoch regresses the same targets (the reference
            # updates per minibatch; with its beta of 0.99999 both weight every rollout's returns alike).
            policy.value_norm.update(th.as_tensor(buffer.returns[active], device=self.device))
        advantage_stats = self._advantage_stats()
        logs: dict[str, list[float]] = {}
        continue_training = True
        for epoch in range(self.n_epochs):
            for batch in buffer.get(self.batch_size):
                losses = minibatch_losses(
                    policy, batch, clip_range, clip_range_vf, advantage_stats, self.normalize_value, self.huber_delta,
                    self.ent_coef, self.vf_coef,
                )  # fmt: skip
                approx_kl = float(losses["approx_kl"])
                if self.target_kl is not None and approx_kl > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl:.2f}")
                    break
                check_finite(losses)
                grad_norms = policy.optimize(losses["loss"], self.max_grad_norm)
                for key, value in [*((k, v.item()) for k, v in losses.items()), *grad_norms.items()]:
                    logs.setdefault(key, []).append(value)
            self._n_updates += 1
            if not continue_training:
                break
        for key, values in logs.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))
        self.logger.record(
            "train/explained_variance", float(explained_variance(buffer.values[active], buffer.returns[active]))
        )
        if self.normalize_value:
            mean, var = policy.value_norm.mean_var()
            self.logger.record("train/value_norm_mean", float(mean))
            self.logger.record("train/value_norm_std", float(var.sqrt()))
        if not policy.discrete:
            self.logger.record("train/std", float(policy.log_std.detach().exp().mean()))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)

    # --- saving -------------------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_last_active", "_learn_callback"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.actor_optimizer", "policy.value_optimizer"], []
