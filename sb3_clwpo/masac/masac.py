"""MASAC: multi-agent soft actor-critic from pixels, the baseline of the CLWPO paper (Eq. 2-5)."""

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import polyak_update

from sb3_clwpo.common.attention_critic import DEFAULT_CRITIC_TYPE
from sb3_clwpo.common.masking import masked_mean
from sb3_clwpo.common.off_policy import MultiAgentOffPolicyAlgorithm
from sb3_clwpo.common.soft_actor_critic import (
    action_gap,
    make_temperatures,
    resolve_target_entropy,
    soft_actor_loss,
    soft_critic_loss,
    soft_next_value,
    soft_td_target,
    temperature_loss,
)
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from sb3_clwpo.masac.policies import CnnPolicy, MASACPolicy, MlpPolicy


class MASAC(MultiAgentOffPolicyAlgorithm):
    """
    Multi-Agent Soft Actor-Critic (MASAC) with centralised twin critics and decentralised actors.

    Paper (as described in): "Acting Beyond Learning: Imagination-Assisted Decision-Making in the
    Visual-based Multi-Agent Cooperative Scenarios" (Yang et al.), Eq. 2-5; SAC: https://arxiv.org/abs/1801.01290;
    discrete SAC: https://arxiv.org/abs/1910.07207.

    Each agent ``i`` has a CNN encoder and an actor ``pi_i(a^i | o^i)`` on its own observation; its twin
    critics ``Q^m_i(o, a)`` see the joint observation and joint action (Eq. 3), with soft-updated targets
    (``tau`` is the paper's zeta) and the target of Eq. 4. Each agent has its own learned temperature
    ``alpha_i`` (Eq. 5). The encoders are trained by the critic loss; actors use detached features.
    Frame stacking (``make_vec_env(..., frame_stack=k)``) stands in for recurrence.

    :param policy: ``"CnnPolicy"``, ``"MlpPolicy"`` or a ``MASACPolicy`` subclass
    :param env: A ``MultiAgentVecEnv`` from ``sb3_clwpo.make_vec_env``
    :param learning_rate: Learning rate of actors, critics and temperatures (constant or schedule)
    :param buffer_size: Replay buffer size in rows (team steps, summed over env copies)
    :param learning_starts: Agent-steps of uniformly random actions before learning starts
    :param batch_size: Minibatch size (joint transitions)
    :param tau: Soft update coefficient of the target critics (the paper's zeta)
    :param gamma: Discount factor
    :param train_freq: Update the model every ``train_freq`` env steps (of all copies at once)
    :param gradient_steps: Gradient steps per rollout (-1: as many as env steps collected)
    :param update_boost: ``(factor, steps)``: ``factor`` times the gradient steps right after ``learning_starts``,
        falling linearly to 1x over the next ``steps`` env steps (of all copies at once, as ``train_freq``). None:
        ``gradient_steps`` throughout
    :param action_noise: Optional extra exploration noise (continuous actions)
    :param replay_buffer_class: Replay buffer class (default ``MultiAgentSequenceReplayBuffer``)
    :param replay_buffer_kwargs: Keyword arguments of the replay buffer
    :param ent_coef: ``"auto"`` (learned, initial value 1), ``"auto_0.1"`` (learned from 0.1) or a fixed float
    :param target_update_interval: Gradient steps between target updates
    :param target_entropy: ``"auto"`` (``0.89 log|A|`` discrete, ``-act_dim`` continuous) or a float
    :param mixed_precision: bf16 autocast for network passes: ``"auto"``, ``True`` or ``False``
    :param stats_window_size: Episodes averaged for ``rollout/`` statistics
    :param tensorboard_log: Tensorboard log folder
    :param policy_kwargs: Keyword arguments of the policy (``features_dim``, ``net_arch``, ``share_agent_params``...)
    :param verbose: 0 none, 1 info, 2 debug
    :param seed: Seed of the random generators (python, numpy, torch, env)
    :param device: Torch device
    :param _init_setup_model: Build the networks at construction
    """

    # Saves from before the attention critic were trained with the joint one.
    earlier_policy_defaults: ClassVar[dict[str, Any]] = {"critic_type": "joint"}
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"CnnPolicy": CnnPolicy, "MlpPolicy": MlpPolicy}
    policy: MASACPolicy

    def __init__(
        self,
        policy: str | type[MASACPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 100_000,
        learning_starts: int = 5_000,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        update_boost: tuple[float, int] | None = None,
        action_noise: Any = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        mixed_precision: bool | str = "auto",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            seq_len=2,
            mixed_precision=mixed_precision,
            update_boost=update_boost,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            # Recorded in every save, so that load tells it from the joint critic of earlier saves.
            policy_kwargs={"critic_type": DEFAULT_CRITIC_TYPE, **(policy_kwargs or {})},
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
        )
        self.ent_coef = ent_coef
        self.target_entropy = target_entropy
        self.target_update_interval = target_update_interval
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._create_aliases()
        self.target_entropy_value = resolve_target_entropy(self.policy.head, self.target_entropy)
        self.log_ent_coef, self.ent_coef_optimizer = make_temperatures(
            self.ent_coef, self.n_agents, self.device, self.lr_schedule(1)
        )

    def _scheduled_optimizers(self) -> list[th.optim.Optimizer]:
        optimizers = [self.policy.actor_optimizer, self.policy.critic_optimizer]
        return optimizers if self.ent_coef_optimizer is None else [*optimizers, self.ent_coef_optimizer]

    def _update_targets(self) -> None:
        if self._n_updates % self.target_update_interval == 0:
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)

    def _update(self, data: MultiAgentSequenceSamples) -> dict[str, float]:
        """One gradient step of critics (Eq. 3-4), actors (Eq. 2) and temperatures (Eq. 5)."""
        policy, head = self.policy, self.policy.head
        # Row 1 of each window is the next observation. Only row 0's features carry gradient (the critic loss trains the
        # encoder through the state at t), so row 1 is encoded without a graph: one pass over both rows spent half of
        # its convolutions' backward pass, 41% of an fp32 update, on frames whose gradient is zero.
        features = policy.encode(data.observations[:, 0])  # (B, n, F)
        with th.no_grad():
            next_features = policy.encode(data.observations[:, 1])
        batch = features.shape[0]
        state, next_state = features.reshape(batch, -1), next_features.reshape(batch, -1)
        actions, rewards = data.actions[:, 1], data.rewards[:, 1]
        # A window that crosses a reset (row 1 starts an episode) is not a transition; nor is it for an agent that has left.
        valid = (1.0 - data.is_first[:, 1]).unsqueeze(-1) * data.active[:, 0]
        ent_coef = self.log_ent_coef.detach().exp()
        with th.no_grad():
            next_value = soft_next_value(head, policy.target_q_values, next_state, policy.act(next_features), ent_coef)
        target_q = soft_td_target(rewards, data.terminated[:, 1], self.gamma, next_value)
        critic_loss, q_value = soft_critic_loss(head, policy.q_values, state, actions, target_q, valid)
        self._step(policy.critic_optimizer, critic_loss, "critic_loss")

        # Actors on detached features (the encoder learns from the critic), against the updated critics.
        sample = policy.act(features.detach())
        actor_terms, entropy, q_pi = soft_actor_loss(head, policy.q_values, state.detach(), actions, sample, ent_coef)
        # Every sampled state trains the actors (no transition is needed), except those of agents that have left.
        acting = data.active[:, 0]
        actor_loss = masked_mean(actor_terms, acting)
        self._step(policy.actor_optimizer, actor_loss, "actor_loss")

        ent_coef_loss = temperature_loss(self.log_ent_coef, entropy, self.target_entropy_value)
        if self.ent_coef_optimizer is not None:
            self._step(self.ent_coef_optimizer, ent_coef_loss, "ent_coef_loss")

        logs = {
            "train/critic_loss": critic_loss.item(),
            "train/actor_loss": actor_loss.item(),
            "train/ent_coef_loss": ent_coef_loss.item(),
            "train/ent_coef": float(ent_coef.mean()),
            "train/entropy": float(entropy.detach().mean()),
            "train/q_value": float(q_value),
            "train/q_action_gap": action_gap(q_pi, acting),
        }
        for idx, agent in enumerate(self.env_layout.agent_ids if self.env_layout else []):
            logs[f"train/ent_coef/{agent}"] = float(ent_coef[idx])
        return logs

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.actor_optimizer", "policy.critic_optimizer"]
        if self.ent_coef_optimizer is not None:
            state_dicts.append("ent_coef_optimizer")
        return state_dicts, ["log_ent_coef"]
