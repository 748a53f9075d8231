"""
Action heads on agent-batched outputs ``(..., n_agents, k)``.

- ``CategoricalHead``: discrete actions; ``rsample`` gives a straight-through one-hot sample (forward:
  the sampled one-hot; backward: the gradient of the probabilities), used for analytic gradients
  through the latent world and for teammates' actions fed to critics.
- ``TanhGaussianHead``: continuous actions in ``[-1, 1]`` (SB3's normalised action convention),
  reparameterised, with the tanh change-of-variables correction of SAC (Haarnoja et al. 2018, App. C).

Log-probabilities and entropies are computed in fp32 even when the network ran under bf16 autocast.
"""

from typing import NamedTuple

import torch as th
import torch.nn.functional as F
from gymnasium import spaces

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class ActionSample(NamedTuple):
    """A sampled action with the quantities the losses need."""

    action: th.Tensor  # discrete: (..., n) int64; continuous: (..., n, act_dim) in [-1, 1]
    encoded: th.Tensor  # discrete: straight-through one-hot (..., n, A); continuous: = action (reparameterised)
    log_prob: th.Tensor  # (..., n)
    probs: th.Tensor | None  # discrete: (..., n, A); continuous: None
    log_probs: th.Tensor | None  # discrete: (..., n, A) log-probabilities of every action; continuous: None

    def entropy(self) -> th.Tensor:
        """
        The policy's entropy, ``(..., n)``: exact for discrete actions; for continuous ones ``-log pi(a)`` of the
        sampled action, its one-sample estimate (tanh-Gaussian entropy has no closed form).
        """
        if self.probs is not None and self.log_probs is not None:
            return -(self.probs * self.log_probs).sum(-1)
        return -self.log_prob


class CategoricalHead:
    """Categorical distribution over ``n_actions`` from logits ``(..., n, n_actions)``."""

    def __init__(self, n_actions: int) -> None:
        self.n_actions = n_actions
        self.n_outputs = n_actions
        self.action_dim = n_actions  # width of an encoded action (one-hot)

    def sample(self, logits: th.Tensor, deterministic: bool = False) -> ActionSample:
        log_probs = F.log_softmax(logits.float(), dim=-1)
        probs = log_probs.exp()
        if deterministic:
            action = probs.argmax(dim=-1)
        else:
            action = th.multinomial(probs.reshape(-1, self.n_actions), 1).reshape(probs.shape[:-1])
        one_hot = F.one_hot(action, self.n_actions).to(probs.dtype)
        encoded = one_hot + probs - probs.detach()
        log_prob = log_probs.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        return ActionSample(action, encoded, log_prob, probs, log_probs)

    def encode(self, action: th.Tensor) -> th.Tensor:
        """Buffer actions ``(..., n)`` as one-hot ``(..., n, A)``."""
        return F.one_hot(action.long(), self.n_actions).float()


class TanhGaussianHead:
    """Tanh-squashed diagonal Gaussian from ``(..., n, 2 * act_dim)`` (mean, log-std)."""

    def __init__(self, act_dim: int) -> None:
        self.act_dim = act_dim
        self.n_outputs = 2 * act_dim
        self.action_dim = act_dim

    def sample(self, params: th.Tensor, deterministic: bool = False) -> ActionSample:
        mean, log_std = params.float().chunk(2, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        pre_tanh = mean if deterministic else mean + std * th.randn_like(mean)
        action = th.tanh(pre_tanh)
        normal_log_prob = -0.5 * ((pre_tanh - mean) / std) ** 2 - log_std - 0.5 * th.log(th.tensor(2 * th.pi))
        # log|d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)), the numerically stable form.
        log_det = 2.0 * (th.log(th.tensor(2.0)) - pre_tanh - F.softplus(-2.0 * pre_tanh))
        log_prob = (normal_log_prob - log_det).sum(dim=-1)
        return ActionSample(action, action, log_prob, None, None)

    def encode(self, action: th.Tensor) -> th.Tensor:
        return action.float()


ActionHead = CategoricalHead | TanhGaussianHead


def make_action_head(action_space: spaces.Space) -> ActionHead:
    """The head for one agent's action space; Discrete and 1-D Box are supported."""
    if isinstance(action_space, spaces.Discrete):
        return CategoricalHead(int(action_space.n))
    if isinstance(action_space, spaces.Box) and len(action_space.shape) == 1:
        return TanhGaussianHead(int(action_space.shape[0]))
    raise TypeError(f"Unsupported action space {action_space}: sb3_clwpo supports Discrete and 1-D Box actions.")
