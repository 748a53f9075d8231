"""
Command line of the experiments: ``python -m sb3_clwpo.experiments {train,sweep,table,plot,probe,attention,actions,video}``.

    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed 0 --episodes 1000
    python -m sb3_clwpo.experiments train --algo masac --task pistonball_5 --hyperparams learning_starts:2000 n_envs:2
    python -m sb3_clwpo.experiments sweep cpu --log-folder logs/cpu
    python -m sb3_clwpo.experiments sweep cpu --backend ray --address auto --log-folder /shared/logs/cpu
    python -m sb3_clwpo.experiments table --log-folder logs/cpu --at 100,300
    python -m sb3_clwpo.experiments plot --log-folder logs/cpu
    python -m sb3_clwpo.experiments probe logs/cpu/clwpo/cooperative_pong/seed_0 --json probe.json
    python -m sb3_clwpo.experiments attention logs/cpu/clwpo/pistonball_5/seed_0 --out figures --step 20
    python -m sb3_clwpo.experiments actions logs/cpu/clwpo/cooperative_pong/seed_0 --out figures --frames 8
    python -m sb3_clwpo.experiments video logs/cpu/clwpo/pistonball_5/seed_0 --out videos --format gif

Each subcommand imports what it needs when it runs, so ``--help`` stays fast.
"""

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from sb3_clwpo.experiments.results.paper import TARGET_WINDOW
from sb3_clwpo.experiments.runs.registry import ALGOS

# probe's default seed (probe.DEFAULT_SEED), without importing probe (torch) for --help.
DEFAULT_FIGURE_SEED = 123
# probe's return-ceiling defaults (return_ceiling.DEFAULT_STATES, DEFAULT_CONTINUATIONS), for the same reason.
DEFAULT_BRANCH_STATES, DEFAULT_CONTINUATIONS = 32, 2


def parse_marks(text: str) -> list[int]:
    """``"1000,2000"``, ``"1K,2K"`` or ``"250,500"`` -> episode marks."""
    marks = []
    for item in text.split(","):
        item = item.strip().lower()
        try:
            marks.append(int(float(item[:-1]) * 1000) if item.endswith("k") else int(item))
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad episode mark {item!r} in {text!r}") from None
    return marks


def parse_target(text: str) -> tuple[str, float]:
    """``"pistonball_5:25"`` -> ``("pistonball_5", 25.0)``."""
    task, sep, value = text.partition(":")
    try:
        if not (sep and task):
            raise ValueError(text)
        return task, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"target {text!r} is not of the form task:steps") from None


def positive_int(text: str) -> int:
    """An argument that must be an int >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _train(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.runs.stop_request import RunStopped, exit_by_signal
    from sb3_clwpo.experiments.runs.train import train

    try:
        train(
            args.algo,
            args.task,
            seed=args.seed,
            episodes=args.episodes,
            hyperparams=args.hyperparams,
            log_folder=args.log_folder,
            progress_bar=args.progress_bar,
            overwrite=args.overwrite,
            verbose=args.verbose,
            checkpoint_minutes=args.checkpoint_minutes,
        )
    except RunStopped as stopped:
        print(stopped, file=sys.stderr)
        exit_by_signal(stopped.signum)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.runs.sweep import load_sweep, make_backend, run_sweep

    try:
        backend = make_backend(args.backend, args.jobs, args.address, args.cpus_per_job)
    except ImportError as error:  # the ray extra is not installed
        raise SystemExit(f"error: {error}") from None
    results = run_sweep(load_sweep(args.sweep), args.log_folder, backend, dry_run=args.dry_run)
    return int(any(result.returncode != 0 for result in results))


def _table(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.results.table import make_tables

    targets = dict(args.target or [])
    out = args.out or args.log_folder[0]
    text = make_tables(args.log_folder, out, args.at, targets, args.window, args.reps, args.algos, args.tasks)
    print(text)
    return 0


def _plot(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.results.plot import make_plots

    for path in make_plots(args.log_folder, args.out or args.log_folder[0], args.smooth, args.algos, args.tasks):
        print(f"wrote {path}")
    return 0


def _probe(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.probe.probe import run_probe

    print(
        run_probe(
            args.run_folder,
            args.episodes,
            args.steps,
            args.seed,
            args.device,
            args.out,
            args.json,
            args.branch_states,
            args.continuations,
        )
    )
    return 0


def _attention(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.figures.attention import make_attention

    print(make_attention(args.run_folder, args.out, args.step, args.seed, args.device))
    return 0


def _actions(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.figures.action_strip import make_action_strip

    print(make_action_strip(args.run_folder, args.out, args.frames, args.seed, args.device))
    return 0


def _video(args: argparse.Namespace) -> int:
    from sb3_clwpo.experiments.figures.video import make_video

    print(make_video(args.run_folder, args.out, args.format, args.max_steps, args.fps, args.seed, args.device))
    return 0


def _figure_parser(commands: Any, name: str, help_text: str, output: str) -> argparse.ArgumentParser:
    """A subcommand on a finished run folder that plays one deterministic evaluation episode and writes ``output``."""
    parser = commands.add_parser(name, help=help_text)
    parser.add_argument("run_folder", metavar="RUN_FOLDER", help="<log-folder>/<algo>/<task>/seed_<n>/ of a finished run")
    parser.add_argument("--out", help=f"folder of {output} (default: RUN_FOLDER)")
    parser.add_argument("--seed", type=int, default=DEFAULT_FIGURE_SEED, help="seed of the evaluation episode")
    parser.add_argument("--device", default="cpu", help="torch device of the model")
    return parser


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_clwpo.experiments", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train one run into <log-folder>/<algo>/<task>/seed_<seed>/")
    train.add_argument("--algo", required=True, choices=list(ALGOS))
    train.add_argument(
        "--task", default="pistonball_5", help="cooperative_pong, pistonball_5, pistonball_6, pistonball, pursuit"
    )
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--episodes", type=positive_int, default=1000, help="team episodes to train for")
    train.add_argument(
        "--hyperparams",
        nargs="+",
        default=[],
        metavar="KEY:VALUE",
        help="overrides of hyperparams/<algo>.yml, values in YAML (env keys such as n_envs or max_cycles go to the env)",
    )
    train.add_argument("--log-folder", default="logs")
    train.add_argument("--progress-bar", action=argparse.BooleanOptionalAction, default=None, help="default: on in a terminal")
    train.add_argument("--overwrite", action="store_true", help="train again even if the run is finished")
    train.add_argument("--verbose", type=int, default=0, help="SB3 verbosity")
    train.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=15.0,
        help=(
            "checkpoint the run every this many minutes of training, so that a cut-off run resumes (0: never); "
            "Ctrl-C or SIGTERM then checkpoints at the next env step and stops there"
        ),
    )
    train.set_defaults(handler=_train)

    sweep = commands.add_parser("sweep", help="run algorithms x tasks x seeds from a sweep file; finished runs are skipped")
    sweep.add_argument("sweep", help="a protocol name (paper, cpu) or the path of a sweep file")
    sweep.add_argument("--log-folder", default="logs")
    sweep.add_argument("--jobs", type=int, help="runs at once on this machine (local backend; default 1)")
    sweep.add_argument("--dry-run", action="store_true", help="print the commands that would run")
    sweep.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help='local: train subprocesses on this machine; ray: Ray tasks on a cluster (pip install "sb3_clwpo[ray]"; '
        "the log folder must then be on a filesystem every node shares)",
    )
    sweep.add_argument(
        "--address", help="Ray cluster address (ray backend): auto, HOST:6379 or ray://HOST:10001 (default: a local Ray)"
    )
    sweep.add_argument(
        "--cpus-per-job",
        type=positive_int,
        metavar="N",
        help="CPUs Ray reserves for each run (ray backend; default: the run's env num_cpus, at least 1)",
    )
    sweep.set_defaults(handler=_sweep)

    table = commands.add_parser("table", help="Table 1, IQM and time-to-target from run folders (Markdown and CSV)")
    table.add_argument("--log-folder", nargs="+", default=["logs"])
    table.add_argument("--at", type=parse_marks, default=[1000, 2000], help="episode marks, e.g. 1K,2K or 250,500")
    table.add_argument("--out", help="folder of table.md and the CSVs (default: the first --log-folder)")
    table.add_argument("--target", type=parse_target, nargs="+", metavar="TASK:STEPS", help="time-to-target thresholds")
    table.add_argument("--window", type=int, default=TARGET_WINDOW, help="episodes averaged for time-to-target")
    table.add_argument("--reps", type=int, default=2_000, help="bootstrap replications of the IQM intervals")
    table.add_argument("--algos", nargs="+")
    table.add_argument("--tasks", nargs="+")
    table.set_defaults(handler=_table)

    plot = commands.add_parser("plot", help="Fig. 2 (team return vs episodes, vs seconds) and Fig. 5 ablation panels as PNG")
    plot.add_argument("--log-folder", nargs="+", default=["logs"])
    plot.add_argument("--out", help="folder of the PNGs (default: the first --log-folder)")
    plot.add_argument("--smooth", type=int, default=50, help="episodes of the trailing mean of each run's returns")
    plot.add_argument("--algos", nargs="+")
    plot.add_argument("--tasks", nargs="+")
    plot.set_defaults(handler=_plot)

    probe = commands.add_parser(
        "probe", help="diagnostics of a trained CLWPO or MASAC run: Q vs returns, input spread, ridge read-outs of the game"
    )
    probe.add_argument("run_folder", metavar="RUN_FOLDER", help="<log-folder>/<algo>/<task>/seed_<n>/ of a finished run")
    probe.add_argument(
        "--episodes", type=int, default=20, help="episodes of the Q-return correlation (at least this many are played)"
    )
    probe.add_argument(
        "--steps", type=int, default=5_000, help="team steps for the input spread and read-outs (whole episodes)"
    )
    probe.add_argument("--seed", type=int, default=123, help="seed of the probe's env and of the policy's sampling")
    probe.add_argument(
        "--branch-states",
        type=int,
        default=DEFAULT_BRANCH_STATES,
        help="states whose returns the return ceiling (section 4) samples by replaying and continuing them; 0 skips it",
    )
    probe.add_argument(
        "--continuations", type=int, default=DEFAULT_CONTINUATIONS, help="policy continuations from each of those states"
    )
    probe.add_argument("--device", default="cpu", help="torch device of the model")
    probe.add_argument("--out", help="also write the report to this file (a folder: FOLDER/probe.txt)")
    probe.add_argument("--json", help="write the numbers as JSON to this file (a folder: FOLDER/probe.json)")
    probe.set_defaults(handler=_probe)

    attention = _figure_parser(
        commands,
        "attention",
        "Fig. 3: activation-based attention maps of every conv layer of each agent's encoder "
        "(CLWPO, MASAC, MAPPO, MAMBA, PPO)",
        "attention_<algo>_<task>_seed_<n>.png",
    )
    attention.add_argument(
        "--step", type=int, default=None,
        help="team step of the episode whose observations are shown (default: 20, or the middle of a shorter episode)",
    )  # fmt: skip
    attention.set_defaults(handler=_attention)

    actions = _figure_parser(
        commands,
        "actions",
        "Fig. 4: frames of the moments that decide an episode (pong: paddle hits; pistonball: largest rewards), "
        "with every agent's action",
        "actions_<algo>_<task>_seed_<n>.png",
    )
    actions.add_argument("--frames", type=int, default=8, help="panels of the strip")
    actions.set_defaults(handler=_actions)

    video = _figure_parser(
        commands,
        "video",
        "one evaluation episode as a GIF or MP4 with the running team return",
        "<algo>_<task>_seed_<n>.<format>",
    )
    video.add_argument(
        "--format",
        choices=["gif", "mp4"],
        default="gif",
        help='gif (imageio + pillow) or mp4 (needs pip install "imageio[ffmpeg]")',
    )
    video.add_argument("--max-steps", type=int, help="stop after this many team steps (default: the whole episode)")
    video.add_argument("--fps", type=float, default=15, help="frames per second")
    video.set_defaults(handler=_video)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.command == "train":
        from sb3_clwpo.common.tasks import TASKS
        from sb3_clwpo.experiments.runs.train import ConfigurationError

        # A misspelled task or a bad setting is a usage error; errors inside a training keep their traceback.
        if args.task not in TASKS:
            parser.exit(2, f"error: unknown task {args.task!r}; choose one of {', '.join(sorted(TASKS))}.\n")
        try:
            return args.handler(args)
        except ConfigurationError as error:
            parser.exit(2, f"error: {error}\n")
    try:
        return args.handler(args)
    except (ValueError, FileNotFoundError) as error:
        parser.exit(2, f"error: {error}\n")


if __name__ == "__main__":
    sys.exit(main())
