"""MASAC: multi-agent soft actor-critic from pixels, the baseline of the CLWPO paper (Eq. 2-5)."""

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update

from sb3_clwpo.common.distributions import CategoricalHead
from sb3_clwpo.common.off_policy import MultiAgentOffPolicyAlgorithm
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from sb3_clwpo.masac.policies import CnnPolicy, MASACPolicy, MlpPolicy

SelfMASAC = TypeVar("SelfMASAC", bound="MASAC")

# Fraction of the maximum entropy log|A| used as the discrete target entropy (CleanRL's SAC-discrete value;
# the 0.98 of Christodoulou 2019 keeps policies close to uniform for very long).
DISCRETE_TARGET_ENTROPY_SCALE = 0.89


def soft_state_value(
    q_values: th.Tensor, ent_coef: th.Tensor, log_prob: th.Tensor, probs: th.Tensor | None = None
) -> th.Tensor:
    """
    The soft value inside Eq. 4: ``E_a [min_m Q^m(o, a) - alpha_i log pi_i(a | o^i)]``.

    :param q_values: ``(B, n, A)`` min-over-critics Q of every own action (discrete) or ``(B, n)`` of the sampled one
    :param ent_coef: ``(n,)`` temperatures alpha_i
    :param log_prob: ``(B, n, A)`` log-probabilities of every action (discrete) or ``(B, n)`` of the sampled one
    :param probs: ``(B, n, A)`` probabilities (discrete: the expectation is an exact sum), None for continuous
    :return: ``(B, n)``
    """
    if probs is None:
        return q_values - ent_coef * log_prob
    return (probs * (q_values - ent_coef[:, None] * log_prob)).sum(-1)


def soft_td_target(rewards: th.Tensor, terminated: th.Tensor, gamma: float, next_value: th.Tensor) -> th.Tensor:
    """Eq. 4: ``y_i = r^i + gamma (1 - terminated) V_i(o')``; time-limit ends bootstrap. Shapes ``(B, n)``, ``(B,)``."""
    return rewards + (1.0 - terminated).unsqueeze(-1) * gamma * next_value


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
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs,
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
        head = self.policy.head
        if self.target_entropy == "auto":
            if isinstance(head, CategoricalHead):
                self.target_entropy_value = DISCRETE_TARGET_ENTROPY_SCALE * float(np.log(head.n_actions))
            else:
                self.target_entropy_value = -float(head.act_dim)
        else:
            self.target_entropy_value = float(self.target_entropy)
        n_agents = self.n_agents
        if isinstance(self.ent_coef, str) and self.ent_coef.startswith("auto"):
            init_value = float(self.ent_coef.split("_")[1]) if "_" in self.ent_coef else 1.0
            if init_value <= 0:
                raise ValueError(f"The initial value of ent_coef must be > 0, got {init_value}.")
            # One learned temperature per agent (Eq. 5).
            self.log_ent_coef = th.full((n_agents,), np.log(init_value), device=self.device).requires_grad_(True)
            self.ent_coef_optimizer: th.optim.Optimizer | None = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1))
        else:
            self.log_ent_coef = th.full((n_agents,), np.log(float(self.ent_coef)), device=self.device)
            self.ent_coef_optimizer = None

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.policy.actor_optimizer, self.policy.critic_optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        logs: dict[str, list[float]] = {}
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env, seq_len=2)
            for key, value in self._update(data).items():
                logs.setdefault(key, []).append(value)
            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            self.logger.record(f"train/{key}", float(np.mean(values)))

    def _update(self, data: MultiAgentSequenceSamples) -> dict[str, float]:
        """One gradient step of critics (Eq. 3-4), actors (Eq. 2) and temperatures (Eq. 5)."""
        policy, head = self.policy, self.policy.head
        discrete = isinstance(head, CategoricalHead)
        # One encoder pass over both rows of each window; row 1 is the next observation.
        features = policy.encode(data.observations)
        obs_features, next_features = features[:, 0], features[:, 1].detach()
        actions, rewards = data.actions[:, 1], data.rewards[:, 1]
        # A window that crosses a reset (row 1 starts an episode) is not a transition.
        valid = (1.0 - data.is_first[:, 1]).unsqueeze(-1).expand_as(rewards)
        n_valid = valid.sum().clamp(min=1.0)
        ent_coef = self.log_ent_coef.detach().exp()
        action_enc = head.encode(actions)

        with th.no_grad():
            next_sample = policy.act(next_features)
            if discrete:
                # Teammates act from their current policies; agent i's own next action is summed over exactly.
                next_q = th.min(th.stack(policy.q_values(next_features, next_sample.encoded, target=True)), dim=0).values
                assert next_sample.log_probs is not None
                next_v = soft_state_value(next_q, ent_coef, next_sample.log_probs, next_sample.probs)
            else:
                q_list = policy.q_values(next_features, next_sample.action, own_actions=next_sample.action, target=True)
                next_q = th.min(th.stack(q_list), dim=0).values.squeeze(-1)
                next_v = soft_state_value(next_q, ent_coef, next_sample.log_prob)
            target_q = soft_td_target(rewards, data.terminated[:, 1], self.gamma, next_v)

        own = None if discrete else action_enc
        current_q = policy.q_values(obs_features, action_enc, own_actions=own)
        if discrete:
            current_q = [q.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1) for q in current_q]
        else:
            current_q = [q.squeeze(-1) for q in current_q]
        critic_loss = sum(0.5 * (((q - target_q) ** 2) * valid).sum() / n_valid for q in current_q)  # Eq. 3
        assert isinstance(critic_loss, th.Tensor)
        self._check_finite({"critic_loss": critic_loss})
        policy.critic_optimizer.zero_grad()
        critic_loss.backward()
        policy.critic_optimizer.step()

        # Actors (Eq. 2) on detached features, against the just-updated critics (as SB3's SAC);
        # teammates' actions are the buffer actions.
        sample = policy.act(obs_features.detach())
        if discrete:
            with th.no_grad():
                q_pi = th.min(th.stack(policy.q_values(obs_features.detach(), action_enc)), dim=0).values
            assert sample.probs is not None and sample.log_probs is not None
            # Eq. 2 as the exact expectation over agent i's actions: minimise E_pi[alpha log pi - Q].
            actor_terms = -soft_state_value(q_pi, ent_coef, sample.log_probs, sample.probs)
            entropy = -(sample.probs * sample.log_probs).sum(-1)
        else:
            q_list = policy.q_values(obs_features.detach(), action_enc, own_actions=sample.action)
            actor_terms = -soft_state_value(th.min(th.stack(q_list), dim=0).values.squeeze(-1), ent_coef, sample.log_prob)
            entropy = -sample.log_prob
        actor_loss = actor_terms.mean()
        self._check_finite({"actor_loss": actor_loss})
        policy.actor_optimizer.zero_grad()
        actor_loss.backward()
        policy.actor_optimizer.step()

        # Temperatures (Eq. 5): raise alpha_i when agent i's entropy is below the target.
        ent_coef_loss = (self.log_ent_coef * (entropy.detach() - self.target_entropy_value)).mean()
        if self.ent_coef_optimizer is not None:
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()

        logs = {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "ent_coef_loss": ent_coef_loss.item(),
            "ent_coef": float(ent_coef.mean()),
            "entropy": float(entropy.detach().mean()),
            "q_value": float(current_q[0].detach().mean()),
        }
        for idx, agent in enumerate(self.env_layout.agent_ids if self.env_layout else []):
            logs[f"ent_coef/{agent}"] = float(ent_coef[idx])
        return logs

    def learn(
        self: SelfMASAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MASAC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMASAC:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor", "critic", "critic_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.actor_optimizer", "policy.critic_optimizer"]
        if self.ent_coef_optimizer is not None:
            state_dicts.append("ent_coef_optimizer")
        return state_dicts, ["log_ent_coef"]
