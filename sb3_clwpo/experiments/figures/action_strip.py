"""
``actions``: a strip of the full game frames of one deterministic evaluation episode at the moments that decide it,
each with every agent's action on it (the paper's Fig. 4, critical action sequences).

The moments (``pick_steps``):

- ``cooperative_pong``: the steps in which a paddle hits the ball (``paddle_hits``: the ball's x velocity changes
  sign, which in this game only a paddle does; the top and bottom walls flip y) and, when the ball went out, the
  last step; with fewer of them than ``--frames`` the strip adds the steps just before them (the run-up to each);
- every other task (the pistonball tasks: the ball's progress to the left wall): the steps of the largest team
  reward.

Panel ``t`` shows state ``s_t``, the actions chosen on it (``ACTION_NAMES``, from the PettingZoo sources) and the
team reward that followed. The episode is played twice with the same seed: once to find the moments, once to
render just those frames, so that a long episode (pong's 900 steps) is never held in memory as frames.

Usage::

    python -m sb3_clwpo.experiments actions logs/cpu/clwpo/cooperative_pong/seed_0 --out figures --frames 8
"""

from collections.abc import Sequence
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from sb3_clwpo.common.vec_env import MultiAgentVecEnv
from sb3_clwpo.experiments.figures.rendering import Moment, figure_env, load_figure_run, output_path, play, run_name
from sb3_clwpo.experiments.probe.probe import DEFAULT_SEED
from sb3_clwpo.experiments.probe.state import PONG, find_game

DEFAULT_FRAMES = 8
PANEL_INCHES, TITLE_INCHES, CAPTION_INCHES, LINE_INCHES, DPI = 2.2, 0.3, 0.35, 0.14, 100
AGENTS_PER_LINE = 3  # agents' actions per caption line when the team is larger than MAX_AGENT_LINES
MAX_AGENT_LINES = 6

# Discrete action meanings: cooperative_pong.py ("0: do nothing, 1: move up, 2: move down") and pistonball.py
# ("0 to move down ..., 1 to stay still, and 2 to move up"). Continuous pistonball: the signed height change.
_PISTON = ("down", "stay", "up")
ACTION_NAMES: dict[str, tuple[str, ...]] = {
    "cooperative_pong": ("stay", "up", "down"),
    "pistonball_5": _PISTON,
    "pistonball_6": _PISTON,
    "pistonball": _PISTON,
}


def action_labels(task: str, actions: np.ndarray) -> list[str]:
    """Each agent's action as a word (discrete actions of a known task), an index or signed values (Box actions)."""
    names = ACTION_NAMES.get(task)
    labels = []
    for action in np.asarray(actions):
        if np.ndim(action) > 0:
            labels.append(" ".join(f"{value:+.2f}" for value in np.ravel(action)))
        elif names is not None and 0 <= int(action) < len(names):
            labels.append(names[int(action)])
        else:
            labels.append(str(int(action)))
    return labels


def ball_x_velocity(env: MultiAgentVecEnv) -> float:
    """Cooperative pong's ball velocity in x (pixels per step; negative: to the left paddle, ``paddle_0``)."""
    return float(find_game(env, PONG.attributes).ball._speed[0])


def paddle_hits(ball_vx: np.ndarray) -> list[tuple[int, int]]:
    """
    ``(step, paddle)`` of every paddle hit: step ``t`` when the ball's x velocity at state ``t`` and at ``t + 1``
    have opposite signs; paddle 0 (left) when the ball was moving left, 1 (right) otherwise.

    :param ball_vx: The ball's x velocity at the states ``0 .. T`` of an episode
    """
    vx = np.asarray(ball_vx, dtype=np.float64)
    flips = np.flatnonzero(vx[:-1] * vx[1:] < 0)
    return [(int(step), int(vx[step] > 0)) for step in flips]


def largest_reward_steps(rewards: np.ndarray, k: int) -> list[int]:
    """The ``k`` steps of the largest rewards (the earlier of equal ones), in time order."""
    order = np.argsort(-np.asarray(rewards, dtype=np.float64), kind="stable")
    return sorted(int(step) for step in order[:k])


def pick_steps(key_steps: Sequence[int], length: int, k: int) -> list[int]:
    """
    ``min(k, length)`` distinct steps of ``[0, length)`` in time order: the key steps (evenly thinned, the first and
    last kept, when there are more than ``k``), then the steps before and after them, nearest first and the one
    before first; without key steps, ``k`` steps evenly spread over the episode.
    """
    k = min(k, length)
    keys = sorted({int(step) for step in key_steps if 0 <= step < length})
    if not keys:
        return sorted({int(step) for step in np.linspace(0, length - 1, k).round()}) if k > 0 else []
    if len(keys) >= k:
        return [keys[int(index)] for index in np.linspace(0, len(keys) - 1, k).round()]
    chosen = set(keys)
    distance = 1
    while len(chosen) < k:  # k <= length: the loop ends
        for step in keys:
            for neighbour in (step - distance, step + distance):
                if len(chosen) < k and 0 <= neighbour < length:
                    chosen.add(neighbour)
        distance += 1
    return sorted(chosen)


def pong_events(moments: Sequence[Moment], agent_ids: Sequence[str]) -> dict[int, str]:
    """The steps that decide a cooperative_pong episode (``state``: the ball's x velocity) and what happened in each."""
    hits = paddle_hits(np.array([moment.state for moment in moments]))
    events = {step: f"{agent_ids[paddle]} hits" for step, paddle in hits}
    if moments[-1].end == "terminated":  # the game ends only when the ball leaves the screen
        events[moments[-1].step - 1] = "ball out"
    return events


def _caption(step: int, moment: Moment, event: str | None) -> str:
    """A panel's title: its step, what happened in it and the team reward that followed."""
    return f"step {step}{': ' + event if event else ''}\nteam reward {moment.reward:+.2f}"


def _action_text(agent_ids: Sequence[str], labels: Sequence[str]) -> str:
    """One line per agent, or ``AGENTS_PER_LINE`` agents a line (by index) for large teams."""
    if len(agent_ids) <= MAX_AGENT_LINES:
        return "\n".join(f"{agent}: {label}" for agent, label in zip(agent_ids, labels, strict=True))
    pairs = [f"{index}: {label}" for index, label in enumerate(labels)]
    return "\n".join("  ".join(pairs[i : i + AGENTS_PER_LINE]) for i in range(0, len(pairs), AGENTS_PER_LINE))


def plot_action_strip(frames: Sequence[np.ndarray], captions: Sequence[str], actions: Sequence[str], title: str) -> Figure:
    """One row of panels: each frame with its caption above and its agents' actions below."""
    height, width = frames[0].shape[:2]
    lines = max(text.count("\n") + 1 for text in actions)
    image_inches = PANEL_INCHES * height / width
    text_inches = lines * LINE_INCHES + 0.1
    total = TITLE_INCHES + CAPTION_INCHES + image_inches + text_inches
    figure = Figure(figsize=(len(frames) * PANEL_INCHES, total))
    # Margins fixed in inches: the panels keep the frames' aspect whatever room the captions and actions take.
    bottom, top = text_inches / total, 1 - (TITLE_INCHES + CAPTION_INCHES) / total
    figure.subplots_adjust(left=0.01, right=0.99, bottom=bottom, top=top, wspace=0.05)
    axes = figure.subplots(1, len(frames), squeeze=False)[0]
    for ax, frame, caption, text in zip(axes, frames, captions, actions, strict=True):
        ax.imshow(frame, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(caption, fontsize=7)
        ax.text(0.0, -0.02, text, transform=ax.transAxes, va="top", ha="left", fontsize=6, family="monospace")
    figure.suptitle(title, fontsize=9)
    return figure


def make_action_strip(
    run_folder: str | Path,
    out: str | Path | None = None,
    frames: int = DEFAULT_FRAMES,
    seed: int = DEFAULT_SEED,
    device: str = "cpu",
) -> Path:
    """
    Write ``actions_<algo>_<task>_seed_<n>.png``: ``frames`` moments of a deterministic evaluation episode
    (see the module docstring).

    :param run_folder: A finished run folder of CLWPO, MASAC, MAPPO, MAMBA or PPO
    :param out: Folder of the PNG (default: the run folder)
    :param frames: Panels of the strip (fewer when the episode is shorter)
    :param seed: Seed of the episode
    :param device: Torch device of the model
    :return: The PNG's path
    """
    if frames < 1:
        raise ValueError(f"frames (--frames) must be >= 1, got {frames}; pass the number of panels of the strip.")
    config, model = load_figure_run(run_folder, "actions", device)
    task = config["task"]
    read_state: Any = ball_x_velocity if task == "cooperative_pong" else None
    env = figure_env(config, seed, render=True)
    try:
        moments = list(play(model, env, seed, render=False, read_state=read_state))
        length = moments[-1].step
        if length == 0:
            raise ValueError(f"The episode with seed {seed} ended before its first step; pass another --seed.")
        events: dict[int, str] = {}
        if task == "cooperative_pong":
            events = pong_events(moments, env.agent_ids)
            keys = sorted(events)
        else:
            keys = largest_reward_steps(np.array([moment.reward for moment in moments[:-1]]), frames)
        steps = pick_steps(keys, length, frames)
        # The same seed plays the same episode again; now only the chosen states' frames are kept.
        shown: dict[int, np.ndarray] = {}
        for moment in islice(play(model, env, seed, render=True), steps[-1] + 1):
            recorded = moments[moment.step].actions
            if moment.actions is None or recorded is None or not np.array_equal(moment.actions, recorded):
                raise RuntimeError(
                    f"The replayed episode differs from the first at step {moment.step}; it is not deterministic."
                )
            if moment.step in steps and moment.frame is not None:
                shown[moment.step] = moment.frame
    finally:
        env.close()
    agent_ids = list(env.agent_ids)
    captions = [_caption(step, moments[step], events.get(step)) for step in steps]
    actions = [_action_text(agent_ids, action_labels(task, np.asarray(moments[step].actions))) for step in steps]
    title = (
        f"{type(model).__name__} ({config['algo']}) on {task}, seed {seed}: "
        f"{length} steps, team return {moments[-1].team_return:.2f}"
    )
    path = output_path(out, run_folder, f"actions_{run_name(config)}.png")
    plot_action_strip([shown[step] for step in steps], captions, actions, title).savefig(path, dpi=DPI)
    return path
