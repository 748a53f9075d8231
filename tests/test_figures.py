"""``experiments attention / actions / video``: Fig. 3 attention maps, Fig. 4 action strips and episode videos."""

from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
import pytest
import torch as th
import yaml
from PIL import Image
from torch import nn

from sb3_clwpo.common.encoders import AgentImageCNN
from sb3_clwpo.experiments.__main__ import main, make_parser
from sb3_clwpo.experiments.figures import action_strip, attention, video
from sb3_clwpo.experiments.figures.action_strip import (
    action_labels,
    ball_x_velocity,
    largest_reward_steps,
    make_action_strip,
    paddle_hits,
    pick_steps,
    pong_events,
)
from sb3_clwpo.experiments.figures.attention import (
    activation_attention,
    attention_maps,
    conv_layers,
    make_attention,
    newest_frame,
)
from sb3_clwpo.experiments.figures.rendering import Moment, _StepTap, figure_env, load_figure_run, play
from sb3_clwpo.experiments.figures.video import annotate, frame_text, make_video
from sb3_clwpo.experiments.probe.state import PONG
from sb3_clwpo.experiments.runs.train import train
from tests.conftest import TINY_TRAIN, tiny_env

SEED = 7
N_CONVS = 3  # AgentImageCNN and SB3's NatureCNN


def tiny_run(folder: Path, algo: str, task: str, **overrides: Any) -> Path:
    """A 2-episode run of 15-step episodes and tiny networks; evaluations would only slow it down."""
    hyperparams = {**TINY_TRAIN[algo], "eval_freq": 1000, **overrides}
    return train(algo, task, seed=0, episodes=2, hyperparams=hyperparams, log_folder=folder, progress_bar=False)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("logs")


@pytest.fixture(scope="module")
def clwpo_pong(logs: Path) -> Path:
    return tiny_run(logs, "clwpo", "cooperative_pong")


@pytest.fixture(scope="module")
def clwpo_pistonball(logs: Path) -> Path:
    return tiny_run(logs, "clwpo", "pistonball_5")


@pytest.fixture(scope="module")
def masac_pistonball(logs: Path) -> Path:
    return tiny_run(logs, "masac", "pistonball_5")


@pytest.fixture(scope="module")
def masac_pong_shared(logs: Path) -> Path:
    """Shared encoder weights: agents are folded into the batch instead of the channel axis."""
    policy_kwargs = {**TINY_TRAIN["masac"]["policy_kwargs"], "share_agent_params": True}
    return tiny_run(logs, "masac", "cooperative_pong", policy_kwargs=policy_kwargs)


@pytest.fixture(scope="module")
def mappo_pong(logs: Path) -> Path:
    return tiny_run(logs, "mappo", "cooperative_pong")


@pytest.fixture(scope="module")
def mamba_pistonball(logs: Path) -> Path:
    return tiny_run(logs, "mamba", "pistonball_5")


@pytest.fixture(scope="module")
def ppo_pistonball(logs: Path) -> Path:
    return tiny_run(logs, "ppo", "pistonball_5")


def episode(run: Path, **kwargs: Any) -> list[Any]:
    """The moments of the figure commands' evaluation episode of ``run`` with ``SEED``."""
    config, model = load_figure_run(run, "test")
    env = figure_env(config, SEED, render=kwargs.pop("render", False))
    try:
        return list(play(model, env, SEED, **kwargs))
    finally:
        env.close()


# --- attention (Fig. 3) ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("run", "agents"),
    [
        ("clwpo_pistonball", 5),
        ("masac_pong_shared", 2),
        ("ppo_pistonball", 5),
        ("clwpo_pong", 2),
        ("mappo_pong", 2),
        ("mamba_pistonball", 5),
    ],
)
def test_attention_grid(run: str, agents: int, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    path = make_attention(request.getfixturevalue(run), tmp_path, step=3, seed=SEED)
    task = "pistonball_5" if "pistonball" in run else "cooperative_pong"
    assert path.parent == tmp_path and path.name.startswith("attention_") and path.name.endswith(f"_{task}_seed_0.png")
    # Rows: agents; columns: the frame and one map per convolution (the figure's size is fixed per panel).
    panel = attention.PANEL_INCHES * attention.DPI
    width, height = Image.open(path).size
    assert width == round((1 + N_CONVS) * panel)
    assert height == round(agents * panel + attention.TITLE_INCHES * attention.DPI)


def test_attention_maps_are_the_mean_squared_activations(masac_pistonball: Path) -> None:
    _, model = load_figure_run(masac_pistonball, "attention")
    obs = episode(masac_pistonball, max_steps=2)[-1].obs  # (5, 2, 36, 36) uint8
    labels, maps = attention_maps(model, obs)
    assert labels[0].startswith("conv1 (32ch 8x8)") and len(labels) == N_CONVS
    assert maps.shape == (N_CONVS, 5, 36, 36) and maps.min() >= 0.0
    np.testing.assert_allclose(maps.reshape(N_CONVS * 5, -1).max(axis=1), 1.0, rtol=1e-6)
    # Layer 1 by hand: agent i's own grouped channels after the ReLU, squared, averaged, upsampled, scaled.
    encoder: Any = model.policy.encoder
    with th.no_grad(), model.policy.autocast():  # type: ignore[operator]  # the policy's precision, as attention runs it
        x = th.as_tensor(obs).float().reshape(1, 5 * 2, 36, 36) / 255.0
        activation = th.relu(encoder.convs[0](x)).reshape(5, 32, 8, 8)
        by_hand = activation_attention(activation, 5, (36, 36)).numpy()
    np.testing.assert_allclose(maps[0], by_hand, rtol=1e-5, atol=1e-6)
    assert not any(module._forward_hooks for module in encoder.modules())  # the hooks are removed


def test_default_step_of_a_short_episode_is_its_middle(
    masac_pistonball: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    moments = episode(masac_pistonball)  # 15-step episodes (max_cycles 15): shorter than DEFAULT_STEP
    length = moments[-1].step
    assert length < attention.DEFAULT_STEP
    shown: list[np.ndarray] = []
    real = attention.attention_maps
    monkeypatch.setattr(attention, "attention_maps", lambda model, obs: (shown.append(obs), real(model, obs))[1])
    make_attention(masac_pistonball, tmp_path, seed=SEED)
    np.testing.assert_array_equal(shown[0], moments[length // 2].obs)


def test_activation_attention_keeps_agents_apart() -> None:
    # Grouped layout (1, n * C, h, w), agent-major: agent 1's channels 3..5 carry one hot spot, agent 0's none.
    activation = th.zeros(1, 2 * 3, 4, 4)
    activation[0, 3:, 1, 2] = 2.0
    maps = activation_attention(activation, 2, (8, 8))
    assert maps.shape == (2, 8, 8)
    assert (maps[0] == 0).all()  # a silent layer: zeros, not NaN
    assert maps[1].max() == 1.0 and np.unravel_index(int(maps[1].argmax()), (8, 8)) in {(2, 4), (2, 5), (3, 4), (3, 5)}


def test_conv_layers_hook_the_activation_after_each_convolution() -> None:
    encoder = AgentImageCNN(_box((2, 36, 36)), n_agents=3, features_dim=8)
    layers = conv_layers(encoder)
    assert [type(hooked) for _, hooked in layers] == [nn.ReLU] * N_CONVS
    bare = nn.Sequential(nn.Conv2d(1, 2, 3), nn.Flatten())
    assert conv_layers(bare) == [(bare[0], bare[0])]  # no nonlinearity follows: the convolution's own output


def _box(shape: tuple[int, ...]) -> Any:
    from gymnasium import spaces

    return spaces.Box(0, 255, shape, np.uint8)


def test_newest_frame() -> None:
    gray = np.stack([np.zeros((4, 4)), np.full((4, 4), 255)]).astype(np.uint8)  # 2 stacked gray frames
    np.testing.assert_array_equal(newest_frame(gray, frame_stack=2), np.ones((4, 4)))
    colour = np.arange(6 * 2 * 2, dtype=np.uint8).reshape(6, 2, 2)  # 2 stacked RGB frames
    np.testing.assert_allclose(newest_frame(colour, frame_stack=2), np.moveaxis(colour[3:], 0, -1) / 255.0)


# --- actions (Fig. 4) ------------------------------------------------------------------------------------------


def test_action_strip_of_pistonball_shows_the_largest_rewards(masac_pistonball: Path, tmp_path: Path) -> None:
    path = make_action_strip(masac_pistonball, tmp_path, frames=4, seed=SEED)
    assert path == tmp_path / "actions_masac_pistonball_5_seed_0.png"
    width, height = Image.open(path).size
    assert width == round(4 * action_strip.PANEL_INCHES * action_strip.DPI)
    assert height > width / 4 * 2  # pistonball_5's frames are twice as tall as wide
    moments = episode(masac_pistonball)
    rewards = [moment.reward for moment in moments[:-1]]
    steps = pick_steps(largest_reward_steps(np.array(rewards), 4), len(rewards), 4)
    assert len(steps) == 4 and min(rewards[step] for step in steps) >= sorted(rewards)[-4]


def test_action_strip_from_the_command_line(clwpo_pong: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["actions", str(clwpo_pong), "--out", str(tmp_path), "--frames", "3", "--seed", str(SEED)]) == 0
    path = tmp_path / "actions_clwpo_cooperative_pong_seed_0.png"
    assert capsys.readouterr().out.strip() == str(path)
    width, height = Image.open(path).size
    assert width == round(3 * action_strip.PANEL_INCHES * action_strip.DPI) and height < width


def test_paddle_hits_are_x_velocity_sign_flips() -> None:
    # Right, right, (hit by the right paddle) left, left, (hit by the left paddle) right; y flips are wall bounces.
    assert paddle_hits(np.array([3.0, 3.0, -3.0, -3.0, 3.0])) == [(1, 1), (3, 0)]
    assert paddle_hits(np.array([-2.0, -2.0])) == [] and paddle_hits(np.array([1.0])) == []
    # What the strip's captions say: the hits, and the last step when the ball went out.
    moments = [Moment(t, np.zeros(1), None, vx, None, None, 0.0, None) for t, vx in enumerate([3.0, -3.0, -3.0])]
    ended = [*moments[:-1], moments[-1]._replace(end="terminated")]
    assert pong_events(ended, ["paddle_0", "paddle_1"]) == {0: "paddle_1 hits", 1: "ball out"}
    assert pong_events(moments, ["paddle_0", "paddle_1"]) == {0: "paddle_1 hits"}  # the time limit decides nothing


def test_paddle_hits_in_the_game() -> None:
    """A team that follows the ball: its hits are where the ball reaches a paddle's side of the screen."""
    env = tiny_env("cooperative_pong", n_envs=1, max_cycles=150)

    class FollowTheBall:
        def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
            gap = PONG(env)[:, 3]  # ball y - own paddle y; up (1) lowers y
            return np.where(gap < -4, 1, np.where(gap > 4, 2, 0)), None

    def read(env: Any) -> tuple[float, float]:
        return ball_x_velocity(env), float(PONG(env)[0, 0])

    moments = list(play(FollowTheBall(), env, seed=3, render=False, read_state=read))  # type: ignore[arg-type]
    env.close()
    vx, ball_x = (np.array([moment.state[i] for moment in moments]) for i in (0, 1))
    hits = paddle_hits(vx)
    assert len(hits) >= 2 and {paddle for _, paddle in hits} == {0, 1}
    for step, paddle in hits:
        assert (ball_x[step] < 120) if paddle == 0 else (ball_x[step] > 360)  # the outer quarters of 480 pixels


def test_largest_reward_steps_and_pick_steps() -> None:
    assert largest_reward_steps(np.array([0.0, 5.0, 1.0, 5.0, -1.0]), 2) == [1, 3]
    assert largest_reward_steps(np.array([1.0, 1.0, 1.0]), 2) == [0, 1]  # the earlier of equal rewards
    # More key steps than frames: evenly thinned, the first and last kept.
    assert pick_steps([2, 10, 20, 30, 40], 50, 3) == [2, 20, 40]
    # Fewer: the steps just before and after them, nearest first, the one before first.
    assert pick_steps([20], 50, 4) == [18, 19, 20, 21]
    assert pick_steps([49], 50, 3) == [47, 48, 49]  # the run-up to the last step
    assert pick_steps([], 50, 3) == [0, 24, 49]  # nothing decided the episode: spread over it
    assert pick_steps([1, 2], 3, 8) == [0, 1, 2]  # a short episode: all its steps


def test_action_labels() -> None:
    assert action_labels("cooperative_pong", np.array([0, 1, 2])) == ["stay", "up", "down"]
    assert action_labels("pistonball_5", np.array([0, 1, 2])) == ["down", "stay", "up"]
    assert action_labels("pistonball_5", np.array([[0.5], [-1.0]])) == ["+0.50", "-1.00"]  # continuous
    assert action_labels("pursuit", np.array([4])) == ["4"]


# --- video -----------------------------------------------------------------------------------------------------


def test_gif_has_a_frame_per_state(masac_pistonball: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    length = episode(masac_pistonball)[-1].step
    assert main(["video", str(masac_pistonball), "--out", str(tmp_path), "--seed", str(SEED), "--fps", "10"]) == 0
    path = tmp_path / "masac_pistonball_5_seed_0.gif"
    assert capsys.readouterr().out.strip() == str(path)
    frames = imageio.mimread(path)
    assert len(frames) == length + 1  # s_0 .. s_T, the terminal state included
    assert frames[0].shape[:2] == (560, 280)  # pistonball_5's render
    assert Image.open(path).info["duration"] == 100

    short = make_video(masac_pistonball, tmp_path / "short", max_steps=4, seed=SEED)
    assert len(imageio.mimread(short)) == 4 + 1


@pytest.mark.parametrize("run", ["mappo_pong", "mamba_pistonball"])
def test_video_and_strip_of_mappo_and_mamba(run: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    """MAPPO acts without state, MAMBA carries its RSSM state and messages: both play the same episode twice."""
    folder = request.getfixturevalue(run)
    moments, replay = episode(folder, max_steps=6), episode(folder, max_steps=6)
    assert [m.step for m in moments] == list(range(7)) and all(m.actions is not None for m in moments[:-1])
    assert all(np.array_equal(a.actions, b.actions) for a, b in zip(moments[:-1], replay[:-1], strict=True))
    assert len(imageio.mimread(make_video(folder, tmp_path, max_steps=3, seed=SEED))) == 3 + 1
    assert make_action_strip(folder, tmp_path, frames=2, seed=SEED).name.startswith(f"actions_{run.split('_')[0]}_")


def test_mp4(clwpo_pong: Path, tmp_path: Path) -> None:
    pytest.importorskip("imageio_ffmpeg")
    path = make_video(clwpo_pong, tmp_path, video_format="mp4", max_steps=3, seed=SEED)
    assert path.name == "clwpo_cooperative_pong_seed_0.mp4"
    reader: Any = imageio.get_reader(path, format="FFMPEG")
    try:
        assert reader.count_frames() == 3 + 1
    finally:
        reader.close()


def test_the_team_return_is_drawn_in_the_frame(masac_pistonball: Path) -> None:
    moments = episode(masac_pistonball, max_steps=2, render=True)
    frame = moments[-1].frame
    first, second = annotate(frame, frame_text(2, 1.0)), annotate(frame, frame_text(2, -3.5))
    changed = np.argwhere((first != frame).any(axis=-1))
    assert len(changed) > 0 and changed[:, 0].max() < frame.shape[0] // 8  # the text box at the top only
    assert (first != second).any()  # another return, other pixels
    np.testing.assert_array_equal(first[frame.shape[0] // 8 :], frame[frame.shape[0] // 8 :])
    assert frame_text(2, 1.0) == "step 2  team return +1.00"


# --- the shared episode ----------------------------------------------------------------------------------------


def test_play_ends_on_the_terminal_state(clwpo_pong: Path) -> None:
    config, model = load_figure_run(clwpo_pong, "test")
    env = figure_env(config, SEED, render=True)
    moments = list(play(model, env, SEED, read_state=PONG))
    replay = list(play(model, env, SEED, render=False))
    assert not isinstance(env.venv.vec_envs[0].par_env, _StepTap)  # the tap is taken off again
    env.close()
    last = moments[-1]
    assert [moment.step for moment in moments] == list(range(len(moments))) and last.end == "truncated"
    assert last.actions is None and last.reward is None and all(moment.actions is not None for moment in moments[:-1])
    np.testing.assert_allclose(last.team_return, np.sum([moment.reward for moment in moments[:-1]]))
    # The last state is the terminal one, not SuperSuit's reset: the ball is away from the centre it restarts at.
    assert tuple(moments[0].state[0, :2]) == (240.0, 140.0) and tuple(last.state[0, :2]) != (240.0, 140.0)
    assert np.any(last.frame != moments[0].frame) and last.obs.shape == moments[0].obs.shape
    # The same seed plays the same episode (what `actions` relies on).
    assert all(np.array_equal(a.obs, b.obs) for a, b in zip(moments, replay, strict=True))


# --- errors and the command line ------------------------------------------------------------------------------


def test_errors_name_the_argument_and_the_fix(masac_pistonball: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    missing = tmp_path / "logs" / "masac" / "pistonball_5" / "seed_4"
    with pytest.raises(SystemExit) as exit_info:
        main(["attention", str(missing)])
    error = capsys.readouterr().err
    assert exit_info.value.code == 2 and f"error: RUN_FOLDER {missing} has no config.yml or model.zip" in error
    assert f"--algo masac --task pistonball_5 --seed 4 --log-folder {tmp_path / 'logs'}`, then run `attention`" in error

    missing.mkdir(parents=True)
    (missing / "config.yml").write_text(yaml.safe_dump({"algo": "masac", "task": "pistonball_5", "seed": 4}))
    with pytest.raises(FileNotFoundError, match=r"has no model\.zip.*then run `video` on that run folder"):
        make_video(missing)

    qmix = tmp_path / "logs" / "qmix" / "pistonball_5" / "seed_0"
    qmix.mkdir(parents=True)
    (qmix / "config.yml").write_text(yaml.safe_dump({"algo": "qmix", "task": "pistonball_5", "seed": 0}))
    (qmix / "model.zip").write_bytes(b"")
    supports = "actions supports CLWPO, MASAC, MAPPO, MAMBA and PPO"
    with pytest.raises(ValueError, match=rf"'qmix' \(not a registered algorithm\) run; {supports}"):
        make_action_strip(qmix)

    with pytest.raises(SystemExit) as exit_info:
        main(["video", str(masac_pistonball), "--format", "avi"])
    assert exit_info.value.code == 2 and "argument --format: invalid choice: 'avi'" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"format \(--format\) must be one of gif, mp4, got 'avi'"):
        make_video(masac_pistonball, tmp_path, video_format="avi")
    with pytest.raises(ValueError, match=r"max_steps \(--max-steps\) must be >= 1"):
        make_video(masac_pistonball, tmp_path, max_steps=0)
    with pytest.raises(ValueError, match=r"frames \(--frames\) must be >= 1"):
        make_action_strip(masac_pistonball, tmp_path, frames=0)
    with pytest.raises(ValueError, match=r"step \(--step\) 500 is past the end of the episode \(\d+ steps"):
        make_attention(masac_pistonball, tmp_path, step=500)
    with pytest.raises(ValueError, match=r"step \(--step\) must be >= 0"):
        make_attention(masac_pistonball, tmp_path, step=-1)


def test_mp4_without_ffmpeg_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    real = video.importlib.util.find_spec
    monkeypatch.setattr(video.importlib.util, "find_spec", lambda name: None if name == "imageio_ffmpeg" else real(name))
    with pytest.raises(ValueError, match=r'mp4 needs .*pip install "imageio\[ffmpeg\]", or pass --format gif'):
        video.check_format("mp4")


def test_command_line_defaults_are_the_modules() -> None:
    parser = make_parser()
    args = {name: parser.parse_args([name, "RUN"]) for name in ("attention", "actions", "video")}
    assert args["attention"].step is None and args["actions"].frames == action_strip.DEFAULT_FRAMES
    assert (args["video"].fps, args["video"].format, args["video"].max_steps) == (video.DEFAULT_FPS, "gif", None)
    assert all(parsed.seed == attention.DEFAULT_SEED and parsed.out is None for parsed in args.values())
