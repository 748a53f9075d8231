"""
``MultiAgentPolicy``: what every policy of the package shares on top of SB3's ``BasePolicy``.

The flat SB3 batch (``copy * n_agents + agent``) is checked and regrouped by copy here, network
passes run under the policy's mixed-precision setting, and the centralised critics (``critic``,
``critic_target``: ``JointCritic`` modules built by the subclass) are evaluated in fp32 outputs.
"""

from typing import Any

import torch as th
from stable_baselines3.common.policies import BasePolicy

from sb3_clwpo.common.precision import autocast
from sb3_clwpo.common.soft_actor_critic import JointCritic


class MultiAgentPolicy(BasePolicy):
    """Base of the package's policies; subclasses set ``n_agents``, ``mixed_precision``, ``critic``, ``critic_target``."""

    n_agents: int
    mixed_precision: bool
    critic: JointCritic
    critic_target: JointCritic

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
