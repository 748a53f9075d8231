"""
``MultiAgentPolicy``: what every policy of the package shares on top of SB3's ``BasePolicy``.

The flat SB3 batch (``copy * n_agents + agent``) is checked and regrouped by copy here, network
passes run under the policy's mixed-precision setting, and the centralised critics (``critic``,
``critic_target``: ``JointCritic`` modules built by the subclass) are evaluated in fp32 outputs.
"""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from sb3_clwpo.common.attention_critic import TeamAttentionCritic
from sb3_clwpo.common.precision import autocast
from sb3_clwpo.common.soft_actor_critic import JointCritic


def fused_optimizer_kwargs(
    optimizer_class: type[th.optim.Optimizer], optimizer_kwargs: dict[str, Any] | None
) -> dict[str, Any]:
    """
    ``optimizer_kwargs`` with ``fused=True`` for Adam and AdamW, unless the caller chose an implementation.

    The fused step updates all of an optimizer's parameters in one kernel; PyTorch's default on CPU loops over them
    in Python, about ten small operations per tensor. For CLWPO's five optimizers on pistonball_5 (134 tensors,
    16M parameters) one step of each took 8.9 ms fused against 34.3 ms
    (benchmarks/results/hardware/profiling/update_kernels/avx2.txt).
    """
    kwargs = dict(optimizer_kwargs or {})
    if optimizer_class in (th.optim.Adam, th.optim.AdamW) and "fused" not in kwargs and "foreach" not in kwargs:
        kwargs["fused"] = True
    return kwargs


class MultiAgentPolicy(BasePolicy):
    """Base of the package's policies; subclasses set ``n_agents``, ``mixed_precision``, ``critic``, ``critic_target``."""

    n_agents: int
    mixed_precision: bool
    critic: TeamAttentionCritic | JointCritic
    critic_target: TeamAttentionCritic | JointCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        squash_output: bool = False,
        normalize_images: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=fused_optimizer_kwargs(optimizer_class, optimizer_kwargs),
            squash_output=squash_output,
            normalize_images=normalize_images,
        )

    def autocast(self) -> Any:
        """bf16 autocast when mixed precision is on, else a no-op context."""
        return autocast(self.device, self.mixed_precision)

    def group_by_copy(self, flat: th.Tensor) -> th.Tensor:
        """``(n_envs, ...)`` in flat order -> ``(n_copies, n_agents, ...)``, with a clear error for partial teams."""
        if flat.shape[0] % self.n_agents != 0:
            raise ValueError(
                f"predict got {flat.shape[0]} observations; it needs all agents of each env copy "
                f"(a multiple of n_agents={self.n_agents}, flat index copy * n_agents + agent)."
            )
        return flat.reshape(-1, self.n_agents, *flat.shape[1:])

    def q_values(self, state: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None = None) -> list[th.Tensor]:
        """Twin Q of every agent on the joint state (see ``JointCritic``)."""
        with self.autocast():
            return [q.float() for q in self.critic(state, actions, own_actions)]

    def target_q_values(self, state: th.Tensor, actions: th.Tensor, own_actions: th.Tensor | None = None) -> list[th.Tensor]:
        """The same with the soft-updated target critics."""
        with self.autocast():
            return [q.float() for q in self.critic_target(state, actions, own_actions)]
