"""
A per-agent contrastive term for the local latents: an opt-in extension of the CVB (not in the paper).

Eq. 7's InfoNCE scores the *global* latent ``s_t`` against the *joint* observation. Nothing in it asks
each local latent ``s^i_t`` to carry what agent ``i``'s own observation shows: when the agents see
overlapping views (both paddles of cooperative pong see the whole screen), the joint term is satisfied
as soon as the union of the local latents identifies the frame, and one agent's latent can carry almost
nothing. Agent ``i``'s actor reads only ``s^i_t``, so what that latent leaves out, the actor cannot use:
on cooperative pong a ridge read-out of the own paddle's height from paddle_0's local latent has a test
R^2 of -0.01, against 0.98 from the pixels (``benchmarks/results/latent_probe_pong.txt``).

``local_info_nce`` adds, for each agent, the InfoNCE of its noise-free local latent (``local_mean``, what
the actor reads) against its own observation embedding ``e^i_t``, with the other ``B * T - 1`` rows of
the batch as negatives: the term of ``cvb.info_nce`` applied per agent, as CURL (Laskin et al. 2020)
does for one agent. Rows of one window are hard negatives: they differ in the ball and the paddles, so
``s^i_t`` has to keep them.
"""

import torch as th
from torch import nn

from sb3_clwpo.clwpo.cvb import info_nce
from sb3_clwpo.common.layers import AgentMLP


class LocalStateModel(nn.Module):
    """
    The projections of the per-agent contrastive term: ``s^i_t -> u^i`` and ``e^i_t -> v^i`` per agent.

    :param n_agents: Number of agents
    :param local_dim: Local latent size
    :param embed_dim: Encoder features per agent
    :param mlp_dim: Hidden size of the projections
    :param contrast_dim: Size of the projections' outputs
    :param shared: Share the projections' weights between agents
    """

    def __init__(
        self, n_agents: int, local_dim: int, embed_dim: int, mlp_dim: int = 256, contrast_dim: int = 128, shared: bool = False
    ) -> None:
        super().__init__()
        self.latent_projection = AgentMLP(n_agents, local_dim, [mlp_dim], contrast_dim, nn.ELU, shared, layer_norm=True)
        self.embed_projection = AgentMLP(n_agents, embed_dim, [mlp_dim], contrast_dim, nn.ELU, shared, layer_norm=True)


def local_info_nce(
    model: LocalStateModel, local_mean: th.Tensor, embed: th.Tensor, temperature: float = 0.1, center: bool = True
) -> tuple[th.Tensor, th.Tensor]:
    """
    The mean over agents of ``info_nce(u^i, v^i)`` over the ``B * T`` rows of a window batch.

    :param model: The projections
    :param local_mean: ``(B, T, n, Z)`` noise-free local latents (``Posterior.local_mean``)
    :param embed: ``(B, T, n, E)`` encoder features (``Posterior.embed``)
    :param temperature: Softmax temperature of each agent's InfoNCE
    :param center: Centre each agent's inputs on their batch mean (see ``cvb.info_nce``)
    :return: ``(loss, accuracy)``, both averaged over agents
    """
    anchors = model.latent_projection(local_mean).flatten(0, 1)  # (B * T, n, D)
    candidates = model.embed_projection(embed).flatten(0, 1)
    terms = [info_nce(anchors[:, i], candidates[:, i], temperature, center) for i in range(anchors.shape[1])]
    losses, accuracies = zip(*terms, strict=True)
    return th.stack(losses).mean(), th.stack(accuracies).mean()
