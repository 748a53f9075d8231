"""
``video``: one deterministic evaluation episode of a run as a GIF or MP4, the running team return drawn in each frame.

The frames are the full game render (``rgb_array``) of the states ``s_0 .. s_T`` of the episode, the terminal state
included (``rendering.play``), so a video of an episode of ``T`` steps (or of ``--max-steps`` steps, when the episode
is longer) has ``T + 1`` frames. Frame ``t`` reads ``step t`` and the team return ``r_1 + ... + r_t`` (team rewards:
the mean over agents, as the training logs count them).

GIFs are written with imageio's Pillow plugin (``imageio`` and ``pillow``, in the ``experiments`` extra), which holds
every frame until it writes the file (a 900-step cooperative pong episode: about 360 MB; ``--max-steps`` shortens it);
MP4s are streamed to disk by its ffmpeg plugin, which needs ``pip install "imageio[ffmpeg]"``.

Usage::

    python -m sb3_clwpo.experiments video logs/cpu/clwpo/pistonball_5/seed_0 --out videos --fps 15
"""

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from sb3_clwpo.experiments.figures.rendering import figure_env, load_figure_run, output_path, play, run_name
from sb3_clwpo.experiments.probe.probe import DEFAULT_SEED

FORMATS = ("gif", "mp4")
DEFAULT_FPS = 15
# libx264's yuv420p needs even sides; imageio's default (16) would resize most game frames, with a warning.
MP4_MACRO_BLOCK_SIZE = 2


def annotate(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``text`` in white on a black box in its top left corner (a new array)."""
    image = Image.fromarray(np.ascontiguousarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    size = max(10, image.width // 28)
    try:
        font: Any = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        font = ImageFont.load_default()
    _, _, right, bottom = draw.textbbox((4, 2), text, font=font)
    draw.rectangle((0, 0, right + 4, bottom + 3), fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255), font=font)
    return np.asarray(image)


def frame_text(step: int, team_return: float) -> str:
    """The line drawn in frame ``step``."""
    return f"step {step}  team return {team_return:+.2f}"


def check_format(video_format: str) -> None:
    """
    Refuse a format that cannot be written, before the run is loaded and played.

    :raises ValueError: ``video_format`` is not one of ``FORMATS``, or is mp4 without imageio's ffmpeg plugin
    """
    if video_format not in FORMATS:
        raise ValueError(f"format (--format) must be one of {', '.join(FORMATS)}, got {video_format!r}; pass --format gif.")
    if video_format == "mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ValueError(
            'format (--format) mp4 needs imageio\'s ffmpeg plugin: pip install "imageio[ffmpeg]", or pass --format gif.'
        )


def open_writer(path: Path, video_format: str, fps: float) -> Any:
    """An imageio writer (``append_data``, ``close``) of ``path`` in ``video_format`` (``check_format`` first)."""
    import imageio.v2 as imageio

    if video_format == "gif":
        # The Pillow plugin takes the frame duration in milliseconds; loop=0 repeats forever.
        return imageio.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)
    return imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, macro_block_size=MP4_MACRO_BLOCK_SIZE)


def make_video(
    run_folder: str | Path,
    out: str | Path | None = None,
    video_format: str = "gif",
    max_steps: int | None = None,
    fps: float = DEFAULT_FPS,
    seed: int = DEFAULT_SEED,
    device: str = "cpu",
) -> Path:
    """
    Write ``<algo>_<task>_seed_<n>.<format>``: one deterministic evaluation episode (see the module docstring).

    :param run_folder: A finished run folder of CLWPO, MASAC, MAPPO, MAMBA or PPO
    :param out: Folder of the video (default: the run folder)
    :param video_format: ``gif`` or ``mp4``
    :param max_steps: Stop after this many team steps (None: the whole episode)
    :param fps: Frames per second
    :param seed: Seed of the episode
    :param device: Torch device of the model
    :return: The video's path
    """
    check_format(video_format)
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps (--max-steps) must be >= 1, got {max_steps}; leave it out for the whole episode.")
    if fps <= 0:
        raise ValueError(f"fps (--fps) must be > 0, got {fps}; pass e.g. --fps {DEFAULT_FPS}.")
    config, model = load_figure_run(run_folder, "video", device)
    path = output_path(out, run_folder, f"{run_name(config)}.{video_format}")
    env = figure_env(config, seed, render=True)
    writer = None
    try:
        writer = open_writer(path, video_format, fps)
        for moment in play(model, env, seed, max_steps=max_steps):
            assert moment.frame is not None
            writer.append_data(annotate(moment.frame, frame_text(moment.step, moment.team_return)))
    finally:
        if writer is not None:
            writer.close()
        env.close()
    return path
