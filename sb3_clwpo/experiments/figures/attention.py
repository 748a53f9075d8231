"""
``attention``: spatial attention maps of every agent's CNN encoder on one observation (the paper's Fig. 3).

A layer's map is the activation-based attention of Zagoruyko & Komodakis ("Paying More Attention to Attention",
ICLR 2017): the mean over channels of the squared activations, ``F(A) = mean_c A_c^2``, here of each convolution's
output after the nonlinearity that follows it (the ReLU; the convolution's own output where none follows). Each
map is upsampled (bilinear) to the observation's size, scaled by its maximum and drawn with the ``jet`` colormap
over the agent's newest frame (the last of its stacked frames).

The encoders: CLWPO's ``policy.representation.encoder``, MASAC's ``policy.encoder``, MAPPO's ``policy.actor_encoder``
and MAMBA's ``policy.world_model.encoder`` (``AgentImageCNN`` / ``AgentGridCNN``: per-agent ``AgentConv2d`` layers,
agents on the channel axis, agent-major, or folded into the batch with ``share_agent_params``), and the
parameter-sharing PPO's ``NatureCNN`` (agents are its batch). For one env copy all of them lay a layer's output out
as ``(n_agents * channels, h, w)``, agent-major.

The observation is that of step ``--step`` of a deterministic evaluation episode (the run's env, ``--seed``).

Usage::

    python -m sb3_clwpo.experiments attention logs/cpu/clwpo/pistonball_5/seed_0 --out figures --step 20
"""

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from matplotlib.figure import Figure
from stable_baselines3.common.base_class import BaseAlgorithm
from torch import nn
from torch.nn import functional

from sb3_clwpo.experiments.figures.rendering import figure_env, load_figure_run, output_path, play, run_name
from sb3_clwpo.experiments.probe.probe import DEFAULT_SEED
from sb3_clwpo.experiments.runs.config import ENV_SECTION

DEFAULT_STEP = 20
PANEL_INCHES, TITLE_INCHES, DPI = 1.6, 0.5, 100
ALPHA = 0.5  # of the attention map over the frame
# The nonlinearities whose output is a convolution's activation when they follow it in an nn.Sequential.
ACTIVATIONS = (nn.ReLU, nn.LeakyReLU, nn.ELU, nn.GELU, nn.SiLU, nn.Tanh)


def encoder_of(model: BaseAlgorithm, obs: np.ndarray) -> tuple[nn.Module, Callable[[], Any]]:
    """
    The CNN encoder of ``model`` and a call that runs it on the observations of one copy ``(n, *obs_shape)``.

    :raises ValueError: The model has no encoder that ``attention`` knows
    """
    policy: Any = model.policy
    if hasattr(policy, "representation"):  # CLWPO: e^i_t = CNN(o^i_t)
        encoder = policy.representation.encoder
    elif isinstance(getattr(policy, "encoder", None), nn.Module):  # MASAC
        encoder = policy.encoder
    elif isinstance(getattr(policy, "actor_encoder", None), nn.Module):  # MAPPO: the actors' encoder, not the value's
        encoder = policy.actor_encoder
    elif hasattr(policy, "world_model"):  # MAMBA: the world model's encoder, whose embedding the RSSM filters
        encoder = policy.world_model.encoder
    elif isinstance(getattr(policy, "pi_features_extractor", None), nn.Module):  # SB3 PPO: the actor's extractor
        extractor = policy.pi_features_extractor

        def run_sb3() -> Any:
            # obs_to_tensor transposes channel-last frames as SB3 does in predict; extract_features scales images.
            return policy.extract_features(policy.obs_to_tensor(obs)[0], extractor)

        return extractor, run_sb3
    else:
        raise ValueError(f"{type(model).__name__}'s policy {type(policy).__name__} has no CNN encoder that attention knows.")

    def run() -> Any:
        with policy.autocast():  # the policy's own precision (bf16 where it acts in bf16)
            return encoder(th.as_tensor(obs[None], device=policy.device))

    return encoder, run


def conv_layers(encoder: nn.Module) -> list[tuple[nn.Conv2d, nn.Module]]:
    """Each convolution of ``encoder``, in order, with the module whose output is its activation."""
    layers: list[tuple[nn.Conv2d, nn.Module]] = []
    for parent in encoder.modules():
        children = list(parent.children())
        for index, child in enumerate(children):
            if isinstance(child, nn.Conv2d):
                # In an nn.Sequential the next module is what the convolution's output goes through.
                following = children[index + 1] if isinstance(parent, nn.Sequential) and index + 1 < len(children) else None
                layers.append((child, following if isinstance(following, ACTIVATIONS) else child))
    return layers


def activation_attention(activation: th.Tensor, n_agents: int, size: tuple[int, int]) -> th.Tensor:
    """
    ``mean_c A_c^2`` of one copy's layer output, per agent, upsampled to ``size`` and scaled to a maximum of 1.

    :param activation: ``(1, n_agents * C, h, w)`` (grouped, agent-major channels) or ``(n_agents, C, h, w)``
    :return: ``(n_agents, *size)`` in [0, 1] (all zero where a layer is silent)
    """
    height, width = activation.shape[-2:]
    per_agent = activation.float().reshape(n_agents, -1, height, width)
    attention = per_agent.pow(2).mean(dim=1, keepdim=True)
    attention = functional.interpolate(attention, size=size, mode="bilinear", align_corners=False)[:, 0]
    peak = attention.flatten(1).amax(dim=1).clamp_min(1e-12)
    return attention / peak[:, None, None]


@th.no_grad()
def attention_maps(model: BaseAlgorithm, obs: np.ndarray) -> tuple[list[str], np.ndarray]:
    """
    The attention map of every convolution of every agent's encoder on one copy's observations.

    :param model: A loaded CLWPO, MASAC, MAPPO, MAMBA or SB3 PPO model
    :param obs: ``(n_agents, C, H, W)`` as the env returned them
    :return: The layers' labels and their maps, ``(layers, n_agents, H, W)`` in [0, 1]
    """
    encoder, run = encoder_of(model, obs)
    layers = conv_layers(encoder)
    if not layers:
        raise ValueError(f"{type(model).__name__}'s encoder has no convolutions: attention needs a CnnPolicy run.")
    outputs: list[th.Tensor] = []
    # One copy is a batch of one: the encoder runs its grouped convolutions (below encoders.PER_AGENT_CONV_MIN_BATCH),
    # so each hook sees every agent's channels of its layer at once.
    handles = [hooked.register_forward_hook(lambda _m, _i, out: outputs.append(out.detach())) for _, hooked in layers]
    try:
        run()
    finally:
        for handle in handles:
            handle.remove()
    n_agents, size = len(obs), (obs.shape[-2], obs.shape[-1])
    maps = np.stack([activation_attention(out, n_agents, size).cpu().numpy() for out in outputs])
    labels = []
    for index, output in enumerate(outputs):
        height, width = output.shape[-2:]
        labels.append(f"conv{index + 1} ({output.numel() // (n_agents * height * width)}ch {height}x{width})")
    return labels, maps


def newest_frame(agent_obs: np.ndarray, frame_stack: int) -> np.ndarray:
    """The last of an agent's stacked frames ``(C, H, W)``: ``(H, W)`` gray or ``(H, W, 3)`` colour, in [0, 1]."""
    per_frame = agent_obs.shape[0] // max(frame_stack, 1)
    frame = agent_obs[-per_frame:].astype(np.float64)
    frame = np.moveaxis(frame, 0, -1) if per_frame == 3 else frame.mean(axis=0)
    if agent_obs.dtype == np.uint8:
        return frame / 255.0
    return np.clip(frame / frame.max(), 0.0, 1.0) if frame.max() > 0 else frame


def plot_attention(
    frames: Sequence[np.ndarray], labels: Sequence[str], maps: np.ndarray, agent_ids: Sequence[str], title: str
) -> Figure:
    """Rows: agents; columns: the agent's frame, then one overlay per layer (``maps``: ``(layers, agents, H, W)``)."""
    rows, cols = len(agent_ids), 1 + len(labels)
    figure = Figure(figsize=(cols * PANEL_INCHES, rows * PANEL_INCHES + TITLE_INCHES))
    figure.subplots_adjust(left=0.02, right=0.98, bottom=0.01, top=1 - TITLE_INCHES / (rows * PANEL_INCHES + TITLE_INCHES))
    axes = figure.subplots(rows, cols, squeeze=False)
    for row, agent in enumerate(agent_ids):
        cmap = "gray" if frames[row].ndim == 2 else None
        for col in range(cols):
            ax = axes[row, col]
            ax.imshow(frames[row], cmap=cmap, vmin=0.0, vmax=1.0, interpolation="nearest")
            if col > 0:
                ax.imshow(maps[col - 1, row], cmap="jet", alpha=ALPHA, vmin=0.0, vmax=1.0, interpolation="bilinear")
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title("frame" if col == 0 else labels[col - 1], fontsize=7)
        axes[row, 0].set_ylabel(agent, fontsize=7)
    figure.suptitle(title, fontsize=9)
    return figure


def make_attention(
    run_folder: str | Path,
    out: str | Path | None = None,
    step: int | None = None,
    seed: int = DEFAULT_SEED,
    device: str = "cpu",
) -> Path:
    """
    Write ``attention_<algo>_<task>_seed_<n>.png``: the attention maps of every agent's encoder at step ``step``
    of a deterministic evaluation episode (see the module docstring).

    :param run_folder: A finished run folder of CLWPO, MASAC, MAPPO, MAMBA or PPO
    :param out: Folder of the PNG (default: the run folder)
    :param step: Team step of the episode whose observations are shown (0: the first); None: ``DEFAULT_STEP``, or
        the middle of an episode that ends before it (a good pistonball team needs 10-15 steps)
    :param seed: Seed of the episode
    :param device: Torch device of the model
    :return: The PNG's path
    """
    if step is not None and step < 0:
        raise ValueError(f"step (--step) must be >= 0, got {step}; pass the team step of the observation to show.")
    config, model = load_figure_run(run_folder, "attention", device)
    env = figure_env(config, seed)
    wanted = DEFAULT_STEP if step is None else step
    try:
        moments = list(play(model, env, seed, max_steps=wanted, render=False))
    finally:
        env.close()
    moment = moments[-1]
    if moment.step < wanted:
        if step is not None:
            raise ValueError(
                f"step (--step) {step} is past the end of the episode ({moment.step} steps with seed {seed}); "
                f"pass --step {moment.step} or less."
            )
        moment = moments[moment.step // 2]
    step = moment.step
    labels, maps = attention_maps(model, moment.obs)
    frame_stack = int(((config.get("hyperparams") or {}).get(ENV_SECTION) or {}).get("frame_stack", 1))
    frames = [newest_frame(agent_obs, frame_stack) for agent_obs in moment.obs]
    agent_ids = list(env.agent_ids)
    title = f"{type(model).__name__} ({config['algo']}) on {config['task']}: attention at step {step} (seed {seed})"
    path = output_path(out, run_folder, f"attention_{run_name(config)}.png")
    plot_attention(frames, labels, maps, agent_ids, title).savefig(path, dpi=DPI)
    return path
