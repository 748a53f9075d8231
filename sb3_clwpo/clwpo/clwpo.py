"""CLWPO: Contrastive Latent World for Policy Optimization (multi-agent, pixel-based, model-based)."""

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import polyak_update

from sb3_clwpo.clwpo.adaptive_horizon import TeammateErrorTracker, adaptive_rollout_length, fixed_rollout_length
from sb3_clwpo.clwpo.imagination import (
    Imagination,
    ImaginationStart,
    imagination_actor_loss,
    imagination_entropy_weight,
    imagination_value_loss,
    imagine,
    imagined_agents,
)
from sb3_clwpo.clwpo.latent_world_loss import CVBLoss, cvb_loss
from sb3_clwpo.clwpo.policies import CLWPOPolicy, CnnPolicy, MlpPolicy
from sb3_clwpo.clwpo.return_normalization import ReturnNormalizer
from sb3_clwpo.clwpo.teammate_models import teammate_errors, teammate_loss
from sb3_clwpo.clwpo.world_model import Posterior
from sb3_clwpo.common.attention_critic import DEFAULT_CRITIC_TYPE
from sb3_clwpo.common.masking import masked_mean
from sb3_clwpo.common.multi_agent import check_finite, check_number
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

# CLWPO's "auto" target entropy for discrete actions, as a fraction of log|A| (MASAC's is 0.89).
DISCRETE_TARGET_ENTROPY_SCALE = 0.5


class CLWPO(MultiAgentOffPolicyAlgorithm):
    """
    Contrastive Latent World for Policy Optimization (CLWPO).

    Paper: "Acting Beyond Learning: Imagination-Assisted Decision-Making in the Visual-based Multi-Agent
    Cooperative Scenarios" (Yang et al.). Builds on MASAC (Eq. 2-5), DreamerV1 (https://arxiv.org/abs/1912.01603)
    and MAMBA (https://arxiv.org/abs/2205.15023).

    Each update (``train``), in this order, with exactly one representation pass:

    1. sample ``(B, T)`` windows; encode them once: per-agent CNN + GRU + MLP local latents ``s^i_t`` and
       the VAE's global latent ``s_t`` (Eq. 6); agent ``i``'s features are ``f^i_t = [h^i_t, s^i_t, e^i_t]``;
    2. world-model step on the CVB (Eq. 7) plus the variance hinge;
    3. teammate-model step on the detached features (Eq. 8-9), and their errors ``eps_ij``;
    4. MASAC critic step (Eq. 3-4) on every agent's detached features;
    5. HPO actor step: ``model_free_weight * MASAC actor loss (Eq. 2) + self-imagination loss (Eq. 11)``,
       imagining ``h_i`` steps per agent (Eq. 10) from the posterior state, returns divided by their
       percentile scale;
    6. value step (Eq. 12) and temperature step (Eq. 5);
    7. soft target updates (critics: ``tau``; values: ``value_tau``).

    Departures from the paper (why, and what was measured: ``docs/departures.md``): the policies read ``[h^i, s^i, e^i]``
    instead of ``s^i`` (actors) and ``s_t`` (critics), and imagination carries ``h^i`` and predicts ``e^i``; the
    critics' TD error also trains the representation; the variance hinge keeps the global latent's scale;
    imagined returns are normalised by their 5th-95th percentile range (DreamerV3).

    Ablations of the paper are flags: ``contrastive=False`` (CLWPO-rec_obs), ``rollout_length="fixed"``
    (CLWPO-fixed_roll), ``model_free_weight=0`` (CLWPO-image, planning only), ``imagination=False``
    (CLWPO-masac, model-free only: Fig. 5(c)).

    :param policy: ``"CnnPolicy"``, ``"MlpPolicy"`` or a ``CLWPOPolicy`` subclass
    :param env: A ``MultiAgentVecEnv`` from ``sb3_clwpo.make_vec_env``
    :param learning_rate: Learning rate of actors, critics, values and teammate models
    :param world_model_learning_rate: Learning rate of the representation model and latent world
    :param buffer_size: Replay buffer size in rows (team steps, summed over env copies)
    :param learning_starts: Agent-steps of uniformly random actions before learning starts
    :param batch_size: Number of windows per update (``B``)
    :param seq_len: Window length ``T`` (the paper's sequence length)
    :param tau: Soft update coefficient of the target critics (the paper's zeta)
    :param value_tau: Soft update coefficient of the slow value targets
    :param gamma: Discount factor
    :param lam: Lambda of the imagination lambda-returns
    :param train_freq: Update every ``train_freq`` env steps (of all copies at once)
    :param gradient_steps: Gradient steps per rollout
    :param update_boost: ``(factor, steps)``: ``factor`` times the gradient steps right after ``learning_starts``,
        falling linearly to 1x over the next ``steps`` env steps (of all copies at once, as ``train_freq``). None:
        ``gradient_steps`` throughout
    :param rollout_length: ``"adaptive"`` (Eq. 10, ``h_i = max(1, ceil(k min_j eps_ij / max_j eps_ij))``) or ``"fixed"`` (k)
    :param rollout_k: The initial rollout length ``k``
    :param imagination_batch_size: Number of posterior states (of the ``B * T`` in a batch) that imagination
        starts from, drawn at random each update; None: all of them. Imagination costs ``n`` trajectories
        per start, so this bounds its share of an update on CPU
    :param n_imagined: Agents whose own trajectories are imagined from each start: every agent in a team of at most
        this many, else this many drawn at random per start. Each trajectory steps the whole team, so imagining all
        ``n`` costs ``n^2`` per start; a fixed number keeps the cost linear in the team. None: every agent
    :param model_free_weight: ``alpha_HPO``, weight of the MASAC actor loss in the HPO objective (0: CLWPO-image)
    :param imagination: Self-imagination (Eq. 10-12) in the HPO objective. False gives CLWPO-masac, Fig. 5(c)'s
        "MASAC only" arm: MASAC on the learned features alone, without imagination and the value functions only
        it reads (nor their cost); the world model and the teammate models still train
    :param contrastive: InfoNCE state model (True) or pixel reconstruction (False: CLWPO-rec_obs)
    :param kl_scale: Weight of the transition KL in the CVB
    :param vae_kl_scale: Weight of the VAE KL in the CVB
    :param free_nats: Free nats of the transition KL
    :param kl_balance: KL balancing of the transition KL: the weight of the side that trains the prior
        (DreamerV2); the rest regularises the posterior
    :param contrastive_temperature: Temperature of the InfoNCE term (Eq. 7); smaller sharpens the scores
    :param variance_weight: Weight of the variance hinge in the world-model loss (``cvb.variance_hinge``):
        it keeps each noise-free latent dimension's std over a batch at 1 or more. 0 gives Eq. 7 alone
    :param error_decay: Smoothing of the teammate-model errors over updates
    :param critic_representation_weight: Weight of the critic loss (Eq. 3) in the representation model's
        objective: the critics' TD error also shapes the encoder, GRU and local MLP through the features they
        read (as SAC-AE and DrQ train their encoders, and as MASAC's encoder learns here), so that the
        features keep what the values depend on; the actors still read detached features. 0 gives the paper's
        CVB-only representation
    :param ent_coef: ``"auto"`` (learned from 1), ``"auto_<init>"`` or a fixed float: per-agent temperatures
        (Eq. 5). From 1, as MASAC: the near-uniform play of the first episodes gives the world model and the critics
        varied data (from 0.1 the policies committed within 40 episodes and two pistonball_5 seeds of three never
        learned; screens 22 and 24, ``docs/experiments.md``)
    :param ent_coef_learning_rate: Learning rate of the temperatures (Eq. 5); None: ``learning_rate`` (SB3's
        SAC). Adam moves ``log alpha`` by about this much per update, and CLWPO updates once per ``train_freq`` env
        steps, so at ``learning_rate`` a temperature moves by only about 0.2 in log space over a 300-episode run.
        The default, 10 times that, let pistonball_5's temperatures follow the policies (screens 13-14,
        ``docs/experiments.md``)
    :param target_entropy: ``"auto"`` or a float. ``"auto"``: ``0.5 log|A|`` for discrete actions (half of a uniform
        policy's; MASAC's 0.89 drove the policies back towards uniform once they had learned pistonball_5),
        ``-act_dim`` for continuous ones
    :param action_noise: Optional extra exploration noise (continuous actions)
    :param replay_buffer_class: Replay buffer class (default ``MultiAgentSequenceReplayBuffer``)
    :param replay_buffer_kwargs: Keyword arguments of the replay buffer
    :param mixed_precision: bf16 autocast for network passes: ``"auto"``, ``True`` or ``False``
    :param stats_window_size: Episodes averaged for ``rollout/`` statistics
    :param tensorboard_log: Tensorboard log folder
    :param policy_kwargs: Keyword arguments of the policy (latent sizes, ``net_arch``, ``share_agent_params``...)
    :param verbose: 0 none, 1 info, 2 debug
    :param seed: Seed of the random generators
    :param device: Torch device
    :param _init_setup_model: Build the networks at construction
    """

    # Saves from before the attention critic were trained with the joint one.
    earlier_policy_defaults: ClassVar[dict[str, Any]] = {"critic_type": "joint"}
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"CnnPolicy": CnnPolicy, "MlpPolicy": MlpPolicy}
    earlier_sizes_hint: ClassVar[str] = (
        ', with {"embed_dim": 256, "net_arch": [256, 256]} for a CLWPO saved before the lean heads of 0.2.0a0'
    )
    policy: CLWPOPolicy

    def __init__(
        self,
        policy: str | type[CLWPOPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 3e-4,
        world_model_learning_rate: float = 3e-4,
        buffer_size: int = 100_000,
        learning_starts: int = 5_000,
        batch_size: int = 16,
        seq_len: int = 16,
        tau: float = 0.005,
        value_tau: float = 0.02,
        gamma: float = 0.99,
        lam: float = 0.95,
        train_freq: int | tuple[int, str] = 4,
        gradient_steps: int = 1,
        update_boost: tuple[float, int] | None = None,
        rollout_length: str = "adaptive",
        rollout_k: int = 5,
        imagination_batch_size: int | None = 64,
        n_imagined: int | None = 5,
        model_free_weight: float = 1.0,
        imagination: bool = True,
        contrastive: bool = True,
        kl_scale: float = 1.0,
        vae_kl_scale: float = 0.1,
        free_nats: float = 1.0,
        kl_balance: float = 0.8,
        contrastive_temperature: float = 0.1,
        variance_weight: float = 1.0,
        error_decay: float = 0.99,
        critic_representation_weight: float = 1.0,
        ent_coef: str | float = "auto",
        ent_coef_learning_rate: float | None = 3e-3,
        target_entropy: str | float = "auto",
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        mixed_precision: bool | str = "auto",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if rollout_length not in ("adaptive", "fixed"):
            raise ValueError(f"rollout_length must be 'adaptive' (Eq. 10) or 'fixed', got {rollout_length!r}.")
        check_number("rollout_k", rollout_k, 1, integer=True, hint=" (imagined steps)")
        check_number("imagination_batch_size", imagination_batch_size, 1, integer=True, allow_none=True)
        check_number("n_imagined", n_imagined, 1, integer=True, allow_none=True)
        check_number("model_free_weight (alpha_HPO)", model_free_weight)
        if not isinstance(imagination, bool | np.bool_):
            raise ValueError(f"imagination must be True (HPO) or False (CLWPO-masac, MASAC only), got {imagination!r}.")
        if model_free_weight == 0 and not imagination:
            raise ValueError(
                "model_free_weight=0 with imagination=False leaves nothing to train the actors: "
                "set model_free_weight=0 for CLWPO-image or imagination=False for CLWPO-masac, not both."
            )
        check_number(
            "critic_representation_weight", critic_representation_weight, hint=" (0: the paper's CVB-only representation)"
        )
        check_number("variance_weight", variance_weight, hint=" (0: Eq. 7 alone)")
        if not 0.0 <= kl_balance <= 1.0:
            raise ValueError(f"kl_balance must be in [0, 1] (0.8: DreamerV2's), got {kl_balance!r}.")
        check_number("contrastive_temperature", contrastive_temperature, strict=True, hint=" (default 0.1)")
        # The algorithm's own arguments decide these policy settings; the same key in policy_kwargs would
        # silently win otherwise.
        for key, argument in (("contrastive", "contrastive"), ("world_model_lr", "world_model_learning_rate")):
            if key in (policy_kwargs or {}):
                raise ValueError(f"Pass {argument}=... to CLWPO itself, not policy_kwargs[{key!r}].")
        policy_kwargs = {
            "contrastive": contrastive,
            "world_model_lr": world_model_learning_rate,
            # Recorded in every save, so that load tells it from the joint critic of earlier saves.
            "critic_type": DEFAULT_CRITIC_TYPE,
            **(policy_kwargs or {}),
        }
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
            seq_len=seq_len,
            mixed_precision=mixed_precision,
            update_boost=update_boost,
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
        self.value_tau, self.lam = value_tau, lam
        self.rollout_length, self.rollout_k, self.model_free_weight = rollout_length, int(rollout_k), float(model_free_weight)
        self.imagination_batch_size, self.imagination = imagination_batch_size, bool(imagination)
        self.n_imagined = n_imagined
        self.kl_scale, self.vae_kl_scale, self.free_nats, self.error_decay = kl_scale, vae_kl_scale, free_nats, error_decay
        self.critic_representation_weight = float(critic_representation_weight)
        self.kl_balance, self.contrastive_temperature = float(kl_balance), float(contrastive_temperature)
        self.variance_weight = float(variance_weight)
        if ent_coef_learning_rate is not None:
            check_number("ent_coef_learning_rate", ent_coef_learning_rate, hint=" (None: learning_rate)")
        self.ent_coef, self.target_entropy, self.ent_coef_learning_rate = ent_coef, target_entropy, ent_coef_learning_rate
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._create_aliases()
        self.target_entropy_value = resolve_target_entropy(
            self.policy.head, self.target_entropy, discrete_scale=DISCRETE_TARGET_ENTROPY_SCALE
        )
        temperature_lr = self.lr_schedule(1) if self.ent_coef_learning_rate is None else self.ent_coef_learning_rate
        self.log_ent_coef, self.ent_coef_optimizer = make_temperatures(
            self.ent_coef, self.n_agents, self.device, temperature_lr
        )
        # On load, SB3 restores the saved tracker into __dict__ before calling _setup_model: keep it.
        tracker = getattr(self, "teammate_error_tracker", None)
        if not isinstance(tracker, TeammateErrorTracker) or tracker.n_agents != self.n_agents:
            self.teammate_error_tracker = TeammateErrorTracker(self.n_agents, self.error_decay)
        if not isinstance(getattr(self, "return_normalizer", None), ReturnNormalizer):
            self.return_normalizer = ReturnNormalizer()

    def rollout_horizons(self) -> th.Tensor:
        """The current ``h_i`` of every agent (Eq. 10, or ``k`` when fixed)."""
        if self.rollout_length == "fixed":
            return fixed_rollout_length(self.n_agents, self.rollout_k, self.device)
        return adaptive_rollout_length(self.teammate_error_tracker.errors.to(self.device), self.rollout_k)

    # --- acting -------------------------------------------------------------------------------
    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Act through the recurrent policy; the GRU state records the action actually executed."""
        assert self._last_obs is not None, "self._last_obs was not set"
        policy_action, state = self.policy.predict(
            self._last_obs,  # type: ignore[arg-type]
            self._last_state,
            self._last_episode_starts,
            deterministic=False,
        )
        if self.num_timesteps < learning_starts:
            policy_action = np.array([self.action_space.sample() for _ in range(n_envs)])
        if isinstance(self.action_space, spaces.Box):
            buffer_action = self.policy.scale_action(policy_action)
            if action_noise is not None:
                buffer_action = np.clip(buffer_action + action_noise(), -1, 1)
            action = self.policy.unscale_action(buffer_action)
        else:
            buffer_action = action = policy_action
        executed = self.policy.head.encode(th.as_tensor(buffer_action)).reshape(n_envs, -1).numpy()
        self._last_state = (state[0], state[1], executed.astype(np.float32))
        return action, buffer_action

    # --- training -----------------------------------------------------------------------------
    def _scheduled_optimizers(self) -> list[th.optim.Optimizer]:
        # The world model keeps its own constant learning rate (world_model_learning_rate).
        policy = self.policy
        optimizers = [policy.teammate_optimizer, policy.critic_optimizer, policy.actor_optimizer, policy.value_optimizer]
        # The temperatures follow the schedule unless they have a learning rate of their own.
        if self.ent_coef_optimizer is None or self.ent_coef_learning_rate is not None:
            return optimizers
        return [*optimizers, self.ent_coef_optimizer]

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.policy.value.parameters(), self.policy.value_target.parameters(), self.value_tau)

    def posterior(self, data: MultiAgentSequenceSamples) -> tuple[Posterior, th.Tensor]:
        """
        One representation pass (Eq. 6) over sampled windows, under the autocast that training uses.

        :param data: The sampled windows
        :return: The posterior latents and the encoded previous actions ``(B, T, n, A)`` it was given
        """
        policy = self.policy
        prev_actions = policy.head.encode(data.actions)
        with policy.autocast():
            posterior = policy.representation.observe(data.observations, prev_actions, data.is_first)
        return posterior, prev_actions

    def world_model_loss(self, data: MultiAgentSequenceSamples) -> tuple[Posterior, CVBLoss]:
        """
        ``posterior`` and the CVB (Eq. 7, with this model's weights) on it, before any optimizer step.

        :param data: The sampled windows
        :return: The posterior latents and the CVB terms
        """
        policy = self.policy
        posterior, prev_actions = self.posterior(data)
        cvb = cvb_loss(
            policy.representation, policy.world, posterior, data, prev_actions,
            kl_scale=self.kl_scale, kl_balance=self.kl_balance, free_nats=self.free_nats,
            vae_kl_scale=self.vae_kl_scale, temperature=self.contrastive_temperature,
            variance_weight=self.variance_weight,
        )  # fmt: skip
        return posterior, cvb

    def _update(self, data: MultiAgentSequenceSamples) -> dict[str, float]:
        policy, head, n = self.policy, self.policy.head, self.n_agents
        logs: dict[str, float] = {}
        # 1-2. One representation pass over the windows, then the world model on the CVB (Eq. 7). When the
        # critics shape the representation, its step waits for the critic loss and takes both at once (step 4).
        posterior, cvb = self.world_model_loss(data)
        critic_shaped = self.critic_representation_weight > 0
        if not critic_shaped:
            self._step(policy.world_model_optimizer, cvb.total, "world_model/total")
        for field, value in cvb._asdict().items():
            logs[f"world_model/{field}"] = float(value.detach())
        logs["world_model/local_std"] = float(posterior.local_std.detach().mean())

        # Transitions (t -> t + 1) inside each window, on detached features f^i = [h^i, s^i, e^i]. The local part is
        # the posterior mean: the samples' noise would otherwise dominate the policies' input.
        attached = policy.representation.features(posterior.hidden, posterior.local_mean, posterior.embed)  # (B, T, n, F)
        features = attached.detach()
        # A transition is valid within an episode, for the agents that act at t (not those that have left).
        valid_rows = (1.0 - data.is_first[:, 1:]).flatten()
        active = data.active[:, :-1].flatten(0, 1)  # (N, n)
        valid = valid_rows.unsqueeze(-1) * active
        features_t, features_next = features[:, :-1].flatten(0, 1), features[:, 1:].flatten(0, 1)
        state, next_state = features_t.flatten(-2), features_next.flatten(-2)  # every agent's features side by side
        actions = data.actions[:, 1:].flatten(0, 1)
        rewards = data.rewards[:, 1:].flatten(0, 1)
        terminated = data.terminated[:, 1:].flatten()

        # 3. Teammate models (Eq. 8-9) and their errors, which set the adaptive horizon (Eq. 10).
        mate_loss, mate_params = teammate_loss(policy, features_t, actions, valid)
        self._step(policy.teammate_optimizer, mate_loss, "teammates/loss")
        errors = self.teammate_error_tracker.update(teammate_errors(policy, features_t, mate_params).cpu())
        horizons = self.rollout_horizons()
        logs["teammates/loss"] = mate_loss.item()

        # 4. MASAC critics on every agent's features (Eq. 3-4).
        ent_coef = self.log_ent_coef.detach().exp()
        with th.no_grad():
            next_value = soft_next_value(head, policy.target_q_values, next_state, policy.act(features_next), ent_coef)
            target_q = soft_td_target(rewards, terminated, self.gamma, next_value)
        # The TD target reads the detached features at t + 1 either way; only the critics' input at t may carry
        # gradient, scaled by the weight on its way into the representation (the critics' own gradient is unscaled).
        critic_state = state
        if critic_shaped:
            shaped = attached[:, :-1].flatten(0, 1).flatten(-2)
            critic_state = state + self.critic_representation_weight * (shaped - state)
        critic_loss, q_value = soft_critic_loss(head, policy.q_values, critic_state, actions, target_q, valid)
        if critic_shaped:
            # The CVB does not reach the critics, so their gradient is the critic loss's alone, as without shaping.
            check_finite({"world_model/total": cvb.total})
            self._step((policy.world_model_optimizer, policy.critic_optimizer), cvb.total + critic_loss, "train/critic_loss")
        else:
            self._step(policy.critic_optimizer, critic_loss, "train/critic_loss")

        # 5. HPO actor: alpha_HPO * MASAC (Eq. 2) + self-imagination (Eq. 11) from the posterior states.
        sample = policy.act(features_t)
        masac_terms, entropy, q_pi = soft_actor_loss(head, policy.q_values, state, actions, sample, ent_coef)
        masac_actor_loss = masked_mean(masac_terms, valid)
        actor_loss = self.model_free_weight * masac_actor_loss
        imagined = self._imagine(posterior, data, horizons) if self.imagination else None
        if imagined is not None:
            return_scale = self.return_normalizer.update(imagined.returns, imagined.mask)
            imagination_loss = imagination_actor_loss(
                imagined, imagination_entropy_weight(ent_coef, self.model_free_weight), return_scale
            )
            actor_loss = actor_loss + imagination_loss
        self._step(policy.actor_optimizer, actor_loss, "train/actor_loss")

        # 6. Values on imagined states (Eq. 12) and temperatures (Eq. 5).
        if imagined is not None:
            value_loss = imagination_value_loss(policy, imagined)
            self._step(policy.value_optimizer, value_loss, "train/value_loss")
            imagined_return = (imagined.returns.detach() * imagined.mask).sum() / imagined.mask.sum()
            logs.update(
                {
                    "train/imagination_loss": imagination_loss.item(),
                    "train/imagined_return": float(imagined_return),
                    "train/return_scale": return_scale,
                    "train/value_loss": value_loss.item(),
                }
            )
        ent_coef_loss = temperature_loss(self.log_ent_coef, entropy, self.target_entropy_value)
        if self.ent_coef_optimizer is not None:
            self._step(self.ent_coef_optimizer, ent_coef_loss, "train/ent_coef_loss")

        logs.update(
            {
                "train/critic_loss": critic_loss.item(),
                "train/q_value": float(q_value),
                "train/q_action_gap": action_gap(q_pi, valid),
                "train/actor_loss": actor_loss.item(),
                "train/masac_actor_loss": masac_actor_loss.item(),
                "train/ent_coef": float(ent_coef.mean()),
                "train/entropy": float(entropy.detach().mean()),
                # Between-state std of the policies' input, per dimension (the collapse the variance hinge prevents).
                "train/feature_std": float(features_t.std(dim=0).mean()),
            }
        )
        assert self.env_layout is not None
        off_diagonal = 1.0 - th.eye(n)
        for idx, agent in enumerate(self.env_layout.agent_ids):
            logs[f"rollout_length/{agent}"] = float(horizons[idx])
            logs[f"teammates/error_of_{agent}"] = float((errors[:, idx] * off_diagonal[:, idx]).sum() / max(n - 1, 1))
        return logs

    def _imagine(self, posterior: Posterior, data: MultiAgentSequenceSamples, horizons: th.Tensor) -> Imagination:
        """
        Self-imagination (Eq. 11) of ``h_i`` steps per agent from (a random subset of) the posterior states.

        :param posterior: The representation pass over the windows
        :param data: The sampled windows
        :param horizons: ``(n,)`` rollout lengths ``h_i``
        :return: The imagined trajectories; an agent that has left imagines nothing from there
        """
        # imagine detaches the starts and casts them to fp32 itself.
        start = ImaginationStart(
            *(x.flatten(0, 1) for x in (posterior.policy_global, posterior.hidden, posterior.local_mean, posterior.embed))
        )
        n_starts = start.global_latent.shape[0]
        start_active = data.active.flatten(0, 1)  # (B * T, n)
        if self.imagination_batch_size is not None and self.imagination_batch_size < n_starts:
            rows = th.randperm(n_starts, device=self.device)[: self.imagination_batch_size]
            start = ImaginationStart(*(x[rows] for x in start))
            start_active = start_active[rows]
        agents = None
        if self.n_imagined is not None and self.n_imagined < self.n_agents:
            agents = imagined_agents(start.global_latent.shape[0], self.n_agents, self.n_imagined, self.device)
        imagined = imagine(self.policy, start, horizons, self.gamma, self.lam, agents)
        return imagined._replace(mask=imagined.mask * start_active.gather(1, imagined.agents))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = [
            "policy",
            "policy.world_model_optimizer",
            "policy.teammate_optimizer",
            "policy.critic_optimizer",
            "policy.actor_optimizer",
            "policy.value_optimizer",
        ]
        if self.ent_coef_optimizer is not None:
            state_dicts.append("ent_coef_optimizer")
        return state_dicts, ["log_ent_coef"]
