"""
``ActionGapScale``: temperatures in units of each agent's action gap.

In Eq. 2-4 the temperature ``alpha_i`` trades agent ``i``'s entropy against its critic's values, and the discrete
policy the actor loss aims at is ``softmax(Q_i / alpha_i)``. How far ``Q_i`` ranks agent ``i``'s own actions apart
(its action gap) shrinks as the team grows, since one agent moves a team's return by about ``1 / n`` of what the
team does: at 20 pistons the gaps were 0.15 against temperatures of 0.4-1, and the policies stayed uniform
(entropy ``log 3``) for 40 episodes while the temperatures fell at their learning rate. Multiplying ``alpha_i`` by a
running mean of agent ``i``'s gap makes that trade the same at every team size and reward scale, as PPO's
advantage normalisation makes its policy gradient; Eq. 5 still tunes ``alpha_i`` towards the target entropy.
"""

import torch as th

from sb3_clwpo.common.soft_actor_critic import action_gaps


class ActionGapScale:
    """
    Per-agent bias-corrected running mean of the critics' action gap ``max_a Q - min_a Q``.

    :param n_agents: Number of agents
    :param decay: Weight of the old mean at each update
    :param minimum: Floor of the scale, so that critics that rank nothing do not make the policies greedy at once
    """

    def __init__(self, n_agents: int, decay: float = 0.99, minimum: float = 1e-2) -> None:
        self.n_agents, self.decay, self.minimum = n_agents, decay, minimum
        self.total = th.zeros(n_agents)
        self.weight = 0.0

    def scale(self) -> th.Tensor:
        """``(n,)`` the running gaps (1 before the first update)."""
        if self.weight == 0.0:
            return th.ones(self.n_agents)
        return (self.total / self.weight).clamp_min(self.minimum)

    def update(self, q_values: th.Tensor, valid: th.Tensor) -> None:
        """
        :param q_values: ``(B, n, A)`` Q of every own action (discrete actions; ignored otherwise)
        :param valid: ``(B, n)`` 1 for the states that count
        """
        if q_values.dim() < 3:
            return
        weights = valid.to(q_values.dtype)
        gaps = (action_gaps(q_values.detach()) * weights).sum(0) / weights.sum(0).clamp_min(1.0)
        self.total = self.decay * self.total + (1.0 - self.decay) * gaps.float().cpu()
        self.weight = self.decay * self.weight + (1.0 - self.decay)
