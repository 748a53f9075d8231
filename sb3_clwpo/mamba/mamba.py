"""MAMBA: Multi-Agent Model-Based Approach (Egorov & Shpilman 2022), on the package's off-policy multi-agent base."""

from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_clwpo.common.env_checker import multi_agent_layout
from sb3_clwpo.common.multi_agent import check_finite, check_number, check_range
from sb3_clwpo.common.off_policy import MultiAgentOffPolicyAlgorithm
from sb3_clwpo.common.type_aliases import MultiAgentSequenceSamples
from sb3_clwpo.mamba.imagination import ImaginedTrajectories, imagine, ppo_actor_loss, value_loss
from sb3_clwpo.mamba.policies import CnnPolicy, MAMBAPolicy, MlpPolicy, check_discrete
from sb3_clwpo.mamba.world_model import Posterior, RSSMState
from sb3_clwpo.mamba.world_model_loss import WorldModelLoss, world_model_loss

ADVANTAGE_NORMALIZATIONS = ("std", "none")


class MAMBA(MultiAgentOffPolicyAlgorithm):
    """
    Multi-Agent Model-Based Approach (MAMBA).

    Paper: "Scalable Multi-Agent Model-Based Reinforcement Learning" (Egorov & Shpilman, AAMAS 2022,
    https://arxiv.org/abs/2205.15023); reference implementation ``jbr-ai-labs/mamba``. Builds on DreamerV2
    (https://arxiv.org/abs/2010.02193) and PPO (https://arxiv.org/abs/1707.06347).

    Each update (``train``), in this order:

    1. sample ``(B, T)`` windows; one pass of the world model over them (``world_model.py``): per-agent CNN
       encoder, GRU whose inputs are the agents' ``(z, a)`` embeddings mixed by self-attention across agents,
       discrete ``n_categoricals x n_classes`` latents (straight-through), decoder, reward and continuation heads;
    2. world-model step on reconstruction + reward + continuation + balanced KL (Sec. 4.1, ``world_model_loss.py``),
       after ``world_model_gradient_steps - 1`` steps on windows of their own: the reference trains its world model
       on 60 batches (``MODEL_EPOCHS``) for every 4 of its actor (``EPOCHS``), 15 to one;
    3. imagination of ``horizon`` steps from every posterior state with every agent's actor on its own features
       ``[h^i, z^i]`` and the world model's (communicating) transition; lambda-returns from the attention critic;
    4. ``ppo_epochs`` epochs of minibatches of the imagined steps: PPO-clip actor step (old log-probabilities from
       the imagination pass, entropy bonus ``ent_coef``, annealed by ``ent_coef_decay`` per step) and critic
       regression onto the returns (Sec. 4.2, ``imagination.py``).

    **Execution communicates** (unlike CLWPO, whose agents act on their own observation and GRU state alone): at
    every step of ``predict`` the agents of an env copy pass their previous latents and actions through the world
    model's attention before their GRUs, as in the reference (Sec. 4.2: agents exchange these messages at
    execution), so an agent's action depends on its teammates' previous messages. ``predict`` needs all agents of
    a copy in one call (the flat SB3 batch gives them); decentralised execution without communication is not
    available.

    Defaults are the reference's (``configs/dreamer/DreamerLearnerConfig.py``, ``DreamerAgentConfig.py``): model
    learning rate 2e-4, actor and critic 5e-4, batch 40 windows of 50 steps, horizon 15, 5 PPO epochs of
    minibatches of 2000, clip 0.2, entropy 1e-3 annealed by 0.99998 per actor step, gamma 0.99, lambda 0.95,
    gradient norm 100, 32 x 32 latents, 256-wide networks, KL balance 0.8 without free nats, and after each
    finished episode 4 updates of 15 world-model steps each (the reference's 60 world-model and 4 actor batches
    after each episode of its worker). At these sizes one pistonball_5 update with a single world-model step takes
    about 2 minutes in fp32 on a 2-core CPU (``benchmarks/profiling/mamba_update.py``); the ``cpu`` protocol
    (``experiments/protocols/cpu.yml``) runs MAMBA at smaller ones.

    Departures: each agent has its own network weights, as in the package's other algorithms (the reference shares
    one set: ``policy_kwargs={"share_agent_params": True}``, 1.4x faster per update at the reference's sizes, but
    it learned this package's two-agent test task less well: 5.45 against 7.5+ of 10); the package's CNN encoder and
    deconvolution decoder replace the reference's vector MLPs (pixels);
    the reward head's loss is a half squared error (DreamerV2's unit-variance Gaussian), not the reference's Huber
    error, which fits the median reward: pistonball's per-step rewards have 1st / 99th percentiles of -12 / 14 around a
    median of -0.1 (``world_model_loss.py``); the reference's auxiliary action-prediction ("info") loss and SMAC's
    available-action head are not included;
    PPO trains on all ``horizon`` imagined steps (the reference drops its last one); agents that have left an
    episode (``info["active"]``) are masked out of every loss but the KL; Discrete actions only (as the reference).

    :param policy: ``"CnnPolicy"``, ``"MlpPolicy"`` or a ``MAMBAPolicy`` subclass
    :param env: A ``MultiAgentVecEnv`` from ``sb3_clwpo.make_vec_env`` with Discrete actions
    :param learning_rate: Learning rate of the actors and the critic (``ACTOR_LR``, ``VALUE_LR``)
    :param world_model_learning_rate: Learning rate of the world model (``MODEL_LR``)
    :param buffer_size: Replay buffer size in rows (team steps, summed over env copies)
    :param learning_starts: Agent-steps of uniformly random actions before learning starts
    :param batch_size: Number of windows per update (``B``)
    :param seq_len: Window length ``T`` (``SEQ_LENGTH``)
    :param gamma: Discount factor
    :param lam: Lambda of the imagination lambda-returns (``DISCOUNT_LAMBDA``)
    :param horizon: Imagined steps per start (``HORIZON``)
    :param ppo_epochs: Passes over the imagined steps per update (``PPO_EPOCHS``)
    :param ppo_batch_size: Imagined (all-agent) steps per PPO minibatch (2000 in the reference)
    :param clip_range: PPO's clip ``eps``
    :param ent_coef: Initial weight of the entropy bonus (``ENTROPY``)
    :param ent_coef_decay: Factor applied to ``ent_coef`` after every actor step (``ENTROPY_ANNEALING``)
    :param advantage_normalization: ``"std"`` (mean 0, std 1 per update, the reference on SMAC) or ``"none"`` (the
        reference on Flatland)
    :param imagination_batch_size: Number of posterior states (of the ``B * T`` in a batch) imagination starts
        from, drawn at random each update; None: all of them (the reference)
    :param kl_scale: Weight of the KL term of the world-model loss
    :param reward_scale: Weight of the reward term of the world-model loss: the reconstruction sums over pixels, so
        at 1 it outweighs the reward error by 10-100x in the first updates
    :param kl_balance: KL balancing, the weight of the prior-training side (DreamerV2's 0.8)
    :param free_nats: Free nats of each KL side (0: the reference uses none)
    :param max_grad_norm: Gradient-norm clip of every step (``GRAD_CLIP``, ``GRAD_CLIP_POLICY``)
    :param world_model_gradient_steps: World-model steps per update, each on its own windows, the last on those
        imagination starts from (``MODEL_EPOCHS / EPOCHS``: 60 / 4 in the reference)
    :param train_freq: Update every ``train_freq``: by default ``(1, "episode")``, once per finished team episode
    :param gradient_steps: Updates per ``train_freq`` (``EPOCHS``)
    :param replay_buffer_class: Replay buffer class (default ``MultiAgentSequenceReplayBuffer``)
    :param replay_buffer_kwargs: Keyword arguments of the replay buffer
    :param mixed_precision: bf16 autocast for network passes: ``"auto"``, ``True`` or ``False``
    :param stats_window_size: Episodes averaged for ``rollout/`` statistics
    :param tensorboard_log: Tensorboard log folder
    :param policy_kwargs: Keyword arguments of the policy (latent sizes, attention, ``net_arch``, ``share_agent_params``)
    :param verbose: 0 none, 1 info, 2 debug
    :param seed: Seed of the random generators
    :param device: Torch device
    :param _init_setup_model: Build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"CnnPolicy": CnnPolicy, "MlpPolicy": MlpPolicy}
    policy: MAMBAPolicy

    def __init__(
        self,
        policy: str | type[MAMBAPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 5e-4,
        world_model_learning_rate: float = 2e-4,
        buffer_size: int = 100_000,
        learning_starts: int = 1_000,
        batch_size: int = 40,
        seq_len: int = 50,
        gamma: float = 0.99,
        lam: float = 0.95,
        horizon: int = 15,
        ppo_epochs: int = 5,
        ppo_batch_size: int = 2000,
        clip_range: float = 0.2,
        ent_coef: float = 1e-3,
        ent_coef_decay: float = 0.99998,
        advantage_normalization: str = "std",
        imagination_batch_size: int | None = None,
        kl_scale: float = 1.0,
        reward_scale: float = 1.0,
        kl_balance: float = 0.8,
        free_nats: float = 0.0,
        max_grad_norm: float = 100.0,
        world_model_gradient_steps: int = 15,
        train_freq: int | tuple[int, str] = (1, "episode"),
        gradient_steps: int = 4,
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
        if env is not None:
            check_discrete(multi_agent_layout(env).action_space)  # type: ignore[arg-type]
        check_number("horizon", horizon, 1, integer=True, hint=" (imagined steps; the reference uses 15)")
        check_number("ppo_epochs", ppo_epochs, 1, integer=True, hint=" (the reference uses 5)")
        model_steps_hint = " (world-model steps per update; the reference's 60 per 4 updates is 15)"
        check_number("world_model_gradient_steps", world_model_gradient_steps, 1, integer=True, hint=model_steps_hint)
        steps_hint = " (imagined steps per minibatch; the reference uses 2000)"
        check_number("ppo_batch_size", ppo_batch_size, 1, integer=True, hint=steps_hint)
        every_state = " (None: every state)"
        check_number("imagination_batch_size", imagination_batch_size, 1, integer=True, allow_none=True, hint=every_state)
        check_range("clip_range", clip_range, 0.0, 1.0, "PPO's eps; the reference uses 0.2")
        check_range("ent_coef", ent_coef, 0.0, float("inf"), "the reference uses 1e-3")
        check_range("ent_coef_decay", ent_coef_decay, 0.0, 1.0, "1 keeps ent_coef constant; the reference uses 0.99998")
        check_range("lam", lam, 0.0, 1.0, "the reference uses 0.95")
        check_range("kl_balance", kl_balance, 0.0, 1.0, "DreamerV2's and MAMBA's 0.8")
        check_range("kl_scale", kl_scale, 0.0, float("inf"), "default 1")
        check_range("reward_scale", reward_scale, 0.0, float("inf"), "default 1, the reference's")
        check_range("free_nats", free_nats, 0.0, float("inf"), "0: the reference uses none")
        check_range("max_grad_norm", max_grad_norm, 1e-12, float("inf"), "the reference uses 100")
        if advantage_normalization not in ADVANTAGE_NORMALIZATIONS:
            raise ValueError(
                f"advantage_normalization must be one of {', '.join(ADVANTAGE_NORMALIZATIONS)} (the reference: 'std'), "
                f"got {advantage_normalization!r}."
            )
        if "world_model_lr" in (policy_kwargs or {}):
            raise ValueError("Pass world_model_learning_rate=... to MAMBA itself, not policy_kwargs['world_model_lr'].")
        policy_kwargs = {"world_model_lr": world_model_learning_rate, **(policy_kwargs or {})}
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            seq_len=seq_len,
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
        self.lam, self.horizon = float(lam), int(horizon)
        self.ppo_epochs, self.ppo_batch_size = int(ppo_epochs), int(ppo_batch_size)
        self.clip_range, self.ent_coef, self.ent_coef_decay = float(clip_range), float(ent_coef), float(ent_coef_decay)
        self.advantage_normalization, self.imagination_batch_size = advantage_normalization, imagination_batch_size
        self.kl_scale, self.kl_balance, self.free_nats = float(kl_scale), float(kl_balance), float(free_nats)
        self.reward_scale = float(reward_scale)
        self.world_model_gradient_steps = int(world_model_gradient_steps)
        self.max_grad_norm = float(max_grad_norm)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._create_aliases()

    def _create_aliases(self) -> None:
        # MAMBA has no target critic: imagination reads the critic as it is before the PPO epochs, as the reference.
        self.actor, self.critic = self.policy.actor, self.policy.critic

    # --- acting -------------------------------------------------------------------------------
    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Act through the communicating recurrent policy; before ``learning_starts``, at random."""
        assert self._last_obs is not None, "self._last_obs was not set"
        action, state = self.policy.predict(
            self._last_obs,  # type: ignore[arg-type]
            self._last_state,
            self._last_episode_starts,
            deterministic=False,
        )
        if self.num_timesteps < learning_starts:
            action = np.array([self.action_space.sample() for _ in range(n_envs)])
            # The recurrent state records the action actually executed.
            executed = self.policy.head.encode(th.as_tensor(action)).reshape(n_envs, -1).numpy()
            state = (state[0], state[1], executed.astype(np.float32))
        self._last_state = state
        return action, action

    # --- training -----------------------------------------------------------------------------
    def _scheduled_optimizers(self) -> list[th.optim.Optimizer]:
        # The world model keeps its own constant learning rate (world_model_learning_rate).
        return [self.policy.actor_optimizer, self.policy.critic_optimizer]

    def _update_targets(self) -> None:
        """MAMBA has no target networks."""

    def _clipped_step(self, optimizer: th.optim.Optimizer, module: th.nn.Module, loss: th.Tensor, name: str) -> None:
        """One step of ``optimizer`` on ``loss`` with the gradient norm of ``module`` clipped to ``max_grad_norm``."""
        check_finite({name: loss})
        optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(module.parameters(), self.max_grad_norm)
        optimizer.step()

    def world_model_loss(self, data: MultiAgentSequenceSamples) -> tuple[Posterior, WorldModelLoss]:
        """
        One world-model pass over sampled windows (under the training autocast) and its loss.

        :param data: The sampled windows
        :return: The posterior and every loss term
        """
        world_model = self.policy.world_model
        with self.policy.autocast():
            posterior = world_model.observe(data.observations, self.policy.head.encode(data.actions), data.is_first)
        loss = world_model_loss(
            world_model, posterior, data, kl_scale=self.kl_scale, kl_balance=self.kl_balance,
            free_nats=self.free_nats, reward_scale=self.reward_scale,
        )  # fmt: skip
        return posterior, loss

    def imagine(self, posterior: Posterior, active: th.Tensor) -> ImaginedTrajectories:
        """
        Imagination of ``horizon`` steps from (a random subset of) the posterior states, with dropout off.

        :param posterior: The world-model pass over the windows
        :param active: ``(B, T, n)`` 1 where the agent acts (the buffer's ``active``): the others' steps are masked
        """
        start = RSSMState(posterior.hidden.flatten(0, 1), posterior.latent.flatten(0, 1))
        start_active = active.flatten(0, 1)
        n_starts = start.hidden.shape[0]
        if self.imagination_batch_size is not None and self.imagination_batch_size < n_starts:
            rows = th.randperm(n_starts, device=self.device)[: self.imagination_batch_size]
            start, start_active = RSSMState(start.hidden[rows], start.latent[rows]), start_active[rows]
        world_model = self.policy.world_model
        world_model.eval()
        try:
            return imagine(self.policy, start, self.horizon, self.gamma, self.lam, start_active)
        finally:
            world_model.train(self.policy.training)

    def advantages(self, imagined: ImaginedTrajectories) -> th.Tensor:
        """``G - V`` of the imagined steps, normalised as ``advantage_normalization`` says (detached)."""
        advantages = imagined.returns - imagined.values
        if self.advantage_normalization == "std":
            counted = advantages[imagined.mask > 0]
            return (advantages - counted.mean()) / (counted.std() + 1e-4)
        return advantages

    def world_model_step(self, data: MultiAgentSequenceSamples) -> tuple[Posterior, WorldModelLoss]:
        """One world-model gradient step on ``data``; returns the posterior (before the step) and the loss terms."""
        posterior, model_loss = self.world_model_loss(data)
        world_model = self.policy.world_model
        self._clipped_step(self.policy.world_model_optimizer, world_model, model_loss.total, "world_model/total")
        return posterior, model_loss

    def _update(self, data: MultiAgentSequenceSamples) -> dict[str, float]:
        policy = self.policy
        # 1-2. World model: its extra steps on fresh windows (as many as ``data`` holds) first, then one on those
        # imagination starts from: world_model_gradient_steps steps for each actor step (the reference's 15 to one).
        for _ in range(self.world_model_gradient_steps - 1):
            self.world_model_step(self._sample_windows(data.observations.shape[0]))
        posterior, model_loss = self.world_model_step(data)
        logs = {f"world_model/{field}": float(value.detach()) for field, value in model_loss._asdict().items()}

        # 3. Imagination from the detached posterior states (imagine runs without gradient).
        imagined = self.imagine(posterior, data.active)
        advantages = self.advantages(imagined)
        samples = (imagined.features, imagined.actions, imagined.old_log_probs, advantages, imagined.returns, imagined.mask)
        features, actions, old_log_probs, advantages, returns, mask = (x.flatten(0, 1) for x in samples)  # (H * N, n, ...)

        # 4. PPO epochs over minibatches of imagined steps: actor, then critic, per minibatch (as the reference).
        totals: dict[str, list[float]] = {}
        for _ in range(self.ppo_epochs):
            order = th.randperm(features.shape[0], device=self.device)
            for rows in order.split(self.ppo_batch_size):
                ppo = ppo_actor_loss(
                    policy.actor_logits(features[rows]), actions[rows], old_log_probs[rows], advantages[rows],
                    self.clip_range, self.ent_coef, mask[rows],
                )  # fmt: skip
                self._clipped_step(policy.actor_optimizer, policy.actor, ppo.loss, "train/actor_loss")
                self.ent_coef *= self.ent_coef_decay
                critic_loss = value_loss(policy.values(features[rows]), returns[rows], mask[rows])
                self._clipped_step(policy.critic_optimizer, policy.critic, critic_loss, "train/value_loss")
                for key, value in (*ppo._asdict().items(), ("value_loss", critic_loss)):
                    totals.setdefault("actor_loss" if key == "loss" else key, []).append(float(value.detach()))
        logs.update({f"train/{key}": float(np.mean(values)) for key, values in totals.items()})
        logs.update(
            {
                "train/ent_coef": self.ent_coef,
                "train/imagined_return": float(imagined.returns.mean()),
                "train/imagined_reward": float(imagined.rewards.mean()),
                "train/value": float(imagined.values.mean()),
            }
        )
        return logs

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.world_model_optimizer", "policy.actor_optimizer", "policy.critic_optimizer"], []
