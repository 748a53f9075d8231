"""Experiments' results: Table 1 numbers and time to target by hand, IQM intervals, Fig. 2 and Fig. 5."""

import csv
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from sb3_clwpo.common.callbacks import EPISODE_LOG_FIELDS
from sb3_clwpo.experiments.__main__ import main, parse_marks
from sb3_clwpo.experiments.results import iqm as iqm_module
from sb3_clwpo.experiments.results.iqm import bootstrap_iqm, iqm_interval
from sb3_clwpo.experiments.results.plot import (
    Panel,
    ablation_panels,
    aggregate,
    algorithm_colors,
    load_curves,
    make_plots,
    seed_label,
    trailing_mean,
)
from sb3_clwpo.experiments.results.table import make_tables, time_to_target
from sb3_clwpo.experiments.runs import folders

# --- table ----------------------------------------------------------------------------------------------


def write_run(root: Path, algo: str, task: str, seed: int, steps: list[int], seconds_per_episode: float = 2.0) -> None:
    """A synthetic run: wall-clock ``seconds_per_episode`` per episode, 5 agents, returns -steps / 10."""
    path = folders.run_dir(root, algo, task, seed)
    path.mkdir(parents=True)
    with open(path / "episodes.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(EPISODE_LOG_FIELDS)
        for episode, (n, total) in enumerate(zip(steps, np.cumsum(steps), strict=True), start=1):
            writer.writerow([episode, n, -n / 10, 5 * total, seconds_per_episode * episode])
    (path / "done").write_text("")


@pytest.fixture
def synthetic_logs(tmp_path: Path) -> Path:
    logs = tmp_path / "logs"
    write_run(logs, "clwpo", "pistonball_5", 0, [40] * 60 + [20] * 60)  # 120 episodes
    write_run(logs, "clwpo", "pistonball_5", 1, [30] * 120)
    write_run(logs, "masac", "pistonball_5", 0, [50] * 100)
    write_run(logs, "masac", "pistonball_5", 1, [60] * 80)  # shorter than the mark 100
    write_run(logs, "clwpo", "cooperative_pong", 0, list(range(1, 151)))  # steps = episode number
    return logs


def test_table_numbers_match_a_hand_computation(synthetic_logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    text = make_tables([synthetic_logs], out, marks=[60, 100, 1000], reps=200)
    table = pd.read_csv(out / "table.csv").set_index(["task", "algo", "mark"])

    def cell(algo: str, mark: int, task: str = "pistonball_5") -> tuple:
        row = table.loc[(task, algo, mark)]
        return row["n_seeds"], row["mean"], row["std"]

    # clwpo seed 0 at 60: 40; at 100: (60 * 40 + 40 * 20) / 100 = 32. Seed 1: 30.
    assert cell("clwpo", 60) == (2, 35.0, 5.0)  # std with ddof=0: |40 - 30| / 2
    assert cell("clwpo", 100) == (2, 31.0, 1.0)
    assert cell("masac", 60) == (2, 55.0, 5.0)
    assert cell("masac", 100) == (1, 50.0, 0.0)  # seed 1 has only 80 episodes
    assert cell("clwpo", 100, "cooperative_pong") == (1, 50.5, 0.0)  # mean of 1..100
    assert table.loc[("pistonball_5", "clwpo", 1000), "n_seeds"] == 0
    assert table.loc[("pistonball_5", "clwpo", 1000), "paper_mean"] == 42.47
    # The paper's other algorithms beside ours, in its column order.
    raw = pd.read_csv(out / "table.csv")
    at_1k = raw[(raw["task"] == "pistonball_5") & (raw["mark"] == 1000)]
    assert list(at_1k["algo"]) == ["clwpo", "masac", "mappo", "mamba"]
    assert "| Pistonball 5agents (↓) | CLWPO | 2 | 35.00 ± 5.00 | - |" in text
    assert "| Pistonball 5agents (↓) | CLWPO | 0 | - | 42.47 ± 17.37 |" in text
    assert (out / "table.md").read_text() == text

    iqm = pd.read_csv(out / "iqm.csv").set_index(["task", "algo", "mark"])
    # Two seeds: the 25%-trimmed mean cuts nothing; bootstrap means lie in [30, 40].
    assert iqm.loc[("pistonball_5", "clwpo", 60), "iqm"] == 35.0
    assert (
        30.0
        <= iqm.loc[("pistonball_5", "clwpo", 60), "ci_low"]
        <= 35.0
        <= iqm.loc[("pistonball_5", "clwpo", 60), "ci_high"]
        <= 40.0
    )
    assert tuple(iqm.loc[("pistonball_5", "masac", 100), ["iqm", "ci_low", "ci_high"]]) == (50.0, 50.0, 50.0)

    hits = pd.read_csv(out / "time_to_target.csv").set_index(["task", "algo", "seed"])
    # clwpo seed 0: the mean of episodes e-49..e is (40 (110 - e) + 20 (e - 60)) / 50 <= 31 from e = 83 on
    # (e = 82: 31.2); env steps then 5 (60 * 40 + 23 * 20) = 14300, wall 2 s x 83.
    assert tuple(hits.loc[("pistonball_5", "clwpo", 0), ["episode", "wall_seconds", "env_steps"]]) == (83, 166.0, 14300)
    assert hits.loc[("pistonball_5", "clwpo", 1), "episode"] == 50  # 30 <= 31 at the first full window
    assert hits.loc[("pistonball_5", "masac", 0), ["episode", "wall_seconds"]].isna().all()  # 50 steps: never
    # Pong (higher is better, >= 100): the mean of e-49..e is e - 24.5 >= 100 from e = 125 on.
    assert hits.loc[("cooperative_pong", "clwpo", 0), "episode"] == 125
    assert "| Pistonball 5agents (↓) | CLWPO | <= 31 | 2/2 | 66.5 ± 16.5 | 2.2 min ± 33 s |" in text


def test_time_to_target_leaves_out_runs_in_progress_below_it(synthetic_logs: Path, tmp_path: Path) -> None:
    # Seed 2 is still running and not at the target yet: it may still reach it, so it is not counted as missing it.
    write_run(synthetic_logs, "clwpo", "pistonball_5", 2, [50] * 40)
    (folders.run_dir(synthetic_logs, "clwpo", "pistonball_5", 2) / "done").unlink()
    text = make_tables([synthetic_logs], tmp_path / "out", marks=[60], reps=50)
    assert "| Pistonball 5agents (↓) | CLWPO | <= 31 | 2/2 | 66.5 ± 16.5 |" in text
    # A finished run that never reached it counts as missing it (MASAC seed 0, 50 steps throughout) ...
    assert "| Pistonball 5agents (↓) | MASAC | <= 31 | 0/2 | - | - |" in text
    # ... and a run in progress that has reached it counts as reaching it.
    write_run(synthetic_logs, "masac", "pistonball_5", 2, [20] * 60)
    (folders.run_dir(synthetic_logs, "masac", "pistonball_5", 2) / "done").unlink()
    text = make_tables([synthetic_logs], tmp_path / "out2", marks=[60], reps=50)
    assert "| Pistonball 5agents (↓) | MASAC | <= 31 | 1/3 | 50.0 ± 0.0 |" in text


# Pursuit runs with the evaders caught per episode, by hand. Each run's mean over the first 2 episodes:
# clwpo seed 0: steps 15, return 2, caught 2; seed 1: steps 20, return 1, caught 5. At 4: seed 0 only (25, 4, 4).
# masac seed 0 was logged before the column existed: it counts for the steps and the return only.
PURSUIT_LOGS = {
    ("clwpo", 0): "episode,steps,team_return,env_steps,wall_seconds,evaders_caught\n"
    "1,10,1,60,1.0,1\n2,20,3,180,2.0,3\n3,30,5,360,3.0,5\n4,40,7,600,4.0,7\n",
    ("clwpo", 1): "episode,steps,team_return,env_steps,wall_seconds,evaders_caught\n"
    "1,20,0,120,1.0,4\n2,20,2,240,2.0,6\n3,20,4,360,3.0,8\n4,20,4,480,4.0,",  # a cut-off last line: 3 episodes
    ("masac", 0): "episode,steps,team_return,env_steps,wall_seconds\n1,30,-1,180,1.0\n2,50,-3,480,2.0\n",
}


def test_episode_metrics_section_matches_a_hand_computation(synthetic_logs: Path, tmp_path: Path) -> None:
    for (algo, seed), text in PURSUIT_LOGS.items():
        path = folders.run_dir(synthetic_logs, algo, "pursuit", seed)
        path.mkdir(parents=True)
        (path / "episodes.csv").write_text(text)
    episodes = folders.load_episodes(folders.run_dir(synthetic_logs, "clwpo", "pursuit", 1) / "episodes.csv")
    np.testing.assert_array_equal(episodes.steps, [20, 20, 20])  # the standard columns as before
    np.testing.assert_array_equal(episodes.extras["evaders_caught"], [4, 6, 8])
    out = tmp_path / "out"
    text = make_tables([synthetic_logs], out, marks=[2, 4], reps=50)
    metrics = pd.read_csv(out / "episode_metrics.csv").set_index(["task", "algo", "mark", "metric"])
    assert set(metrics.index.get_level_values("task")) == {"pursuit"}  # only the task with metric columns

    def cell(algo: str, mark: int, metric: str) -> tuple:
        row = metrics.loc[("pursuit", algo, mark, metric)]
        return row["n_seeds"], row["mean"], row["std"]

    assert cell("clwpo", 2, "steps") == (2, 17.5, 2.5)  # std with ddof=0: |15 - 20| / 2
    assert cell("clwpo", 2, "team_return") == (2, 1.5, 0.5)
    assert cell("clwpo", 2, "evaders_caught") == (2, 3.5, 1.5)
    assert cell("clwpo", 4, "evaders_caught") == (1, 4.0, 0.0)  # seed 1 has 3 full episodes
    assert metrics.loc[("pursuit", "clwpo", 2, "evaders_caught"), "values"] == "2;5"
    assert cell("masac", 2, "steps") == (1, 40.0, 0.0)
    assert cell("masac", 2, "evaders_caught")[0] == 0
    assert "## Team metrics over the first 2 episodes" in text
    assert "| Task | Algorithm | Seeds | Steps | Team return | Evaders caught |" in text
    assert "| Pursuit (↓) | CLWPO | 2 | 17.50 ± 2.50 | 1.50 ± 0.50 | 3.50 ± 1.50 |" in text
    assert "| Pursuit (↓) | MASAC | 1 | 40.00 ± 0.00 | -2.00 ± 0.00 | - |" in text
    assert "| Pursuit (↓) | CLWPO | 1 | 25.00 ± 0.00 | 4.00 ± 0.00 | 4.00 ± 0.00 |" in text  # at 4 episodes

    # Tables without any metric column have no such section and no episode_metrics.csv (a stale one is removed).
    shutil.rmtree(synthetic_logs / "clwpo" / "pursuit")
    shutil.rmtree(synthetic_logs / "masac" / "pursuit")
    text = make_tables([synthetic_logs], out, marks=[2], reps=50)
    assert "Team metrics" not in text and not (out / "episode_metrics.csv").exists()


def test_time_to_target_custom_threshold_and_iqm_of_one_value() -> None:
    steps = np.array([60.0] * 10 + [10.0] * 10)
    episodes = folders.Episodes(np.arange(1, 21), steps, -steps, np.cumsum(steps), np.arange(1, 21) * 1.5)
    hit = time_to_target(episodes, target=35.0, higher_is_better=False, window=10)
    assert hit is not None and (hit.episode, hit.wall_seconds) == (15, 22.5)  # (5 * 60 + 5 * 10) / 10 = 35
    assert time_to_target(episodes, target=5.0, higher_is_better=False, window=10) is None
    assert iqm_interval([7.0], reps=50) == (7.0, 7.0, 7.0)


def test_numpy_bootstrap_agrees_with_rliable() -> None:
    values = [10.0, 20.0, 30.0, 40.0, 100.0]
    iqm, low, high = bootstrap_iqm(values, reps=2_000)
    assert iqm == 30.0  # 25% trimmed from each end of 5 values: mean of 20, 30, 40
    assert 10.0 <= low < iqm < high <= 100.0
    if iqm_module._rliable() is None:
        pytest.skip("rliable cannot be imported here (arch / pandas versions); the numpy bootstrap is used")
    rl_iqm, rl_low, rl_high = iqm_interval(values, reps=2_000)
    assert rl_iqm == iqm and abs(rl_low - low) < 5.0 and abs(rl_high - high) < 5.0


def test_cli_table_and_marks(synthetic_logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert parse_marks("1K,2K") == [1000, 2000] and parse_marks("250, 500") == [250, 500]
    out = tmp_path / "cli"
    argv = ["table", "--log-folder", str(synthetic_logs), "--at", "60,100", "--out", str(out), "--reps", "100"]
    assert main([*argv, "--target", "pistonball_5:45"]) == 0
    assert "Average episode steps over the first 60 episodes" in capsys.readouterr().out
    hits = pd.read_csv(out / "time_to_target.csv").set_index(["task", "algo", "seed"])
    assert hits.loc[("pistonball_5", "clwpo", 0), "episode"] == 50  # 40 <= 45 from the first window on
    with pytest.raises(SystemExit):
        main(["table", "--log-folder", str(tmp_path / "nothing")])
    # A misspelled task is a one-line usage error, not a traceback from inside train().
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--algo", "clwpo", "--task", "pistonbal"])
    assert stopped.value.code == 2
    assert "unknown task 'pistonbal'; choose one of" in capsys.readouterr().err
    # So is a setting that the algorithm refuses before training starts (here seq_len, checked by CLWPO itself).
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--algo", "clwpo", "--task", "pistonball_5", "--log-folder", str(tmp_path / "runs"),
              "--hyperparams", "seq_len:1", "env.image_size:36"])  # fmt: skip
    assert stopped.value.code == 2
    assert "error: clwpo on pistonball_5: seq_len must be an int >= 2" in capsys.readouterr().err
    # And an env setting that make_vec_env refuses.
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--algo", "clwpo", "--task", "pistonball_5", "--log-folder", str(tmp_path / "runs"),
              "--hyperparams", "env.image_size:big"])  # fmt: skip
    assert stopped.value.code == 2 and "error: clwpo on pistonball_5: image_size must be an int" in capsys.readouterr().err
    # Without --out, the table goes beside the runs it reads, never into the repository's benchmarks/results.
    beside = tmp_path / "beside"
    shutil.copytree(synthetic_logs, beside)
    assert main(["table", "--log-folder", str(beside), "--at", "60", "--reps", "100"]) == 0
    assert (beside / "table.md").is_file() and (beside / "table.csv").is_file()


# --- plot -----------------------------------------------------------------------------------------------


def test_smoothing_and_standard_error_by_hand() -> None:
    np.testing.assert_allclose(trailing_mean(np.array([1.0, 2.0, 3.0, 4.0]), 2), [1.0, 1.5, 2.5, 3.5])
    curve = aggregate([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    np.testing.assert_allclose(curve.mean, [2.0, 3.0, 3.0])
    np.testing.assert_allclose(curve.sem, [1.0, 1.0, 0.0])  # std(ddof=1) of (1, 3) is sqrt(2), over sqrt(2) seeds
    np.testing.assert_array_equal(curve.n_seeds, [2, 2, 1])


def test_legend_says_where_a_short_run_ends() -> None:
    assert seed_label("CLWPO", np.array([3, 3, 3])) == "CLWPO (3 seeds)"
    assert seed_label("MASAC", np.array([1, 1])) == "MASAC (1 seed)"
    # A run still going: 2 seeds up to episode 2, then only the finished one.
    assert seed_label("CLWPO", aggregate([np.ones(4), np.ones(2)]).n_seeds) == "CLWPO (2 seeds to episode 2, 1 to 4)"


def test_an_algorithm_has_one_colour_in_every_panel() -> None:
    curve = aggregate([np.ones(3)])
    # Pistonball_6 before CLWPO's and MASAC's rows: MAPPO must keep the colour it has beside them on pistonball_5.
    rows = [[Panel("pistonball_5", dict.fromkeys(["ppo", "mappo", "clwpo", "masac"], curve)),
             Panel("pistonball_6", dict.fromkeys(["ppo", "mappo"], curve))]]  # fmt: skip
    colors = algorithm_colors(rows)
    assert colors == {"clwpo": "C0", "masac": "C1", "mappo": "C2", "ppo": "C3"}  # registry order
    assert len(algorithm_colors([[Panel("a", dict.fromkeys(["mappo"], curve))]])) == 1


def test_plot_writes_figures(synthetic_logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "plots"
    figure_2 = [out / "fig2_returns.png", out / "fig2_returns_wallclock.png"]
    assert make_plots([synthetic_logs], out, smooth=10) == figure_2
    assert "fig5_ablations.png not written" in capsys.readouterr().out
    write_run(synthetic_logs, "clwpo_image", "pistonball_5", 0, [35] * 120)
    written = make_plots([synthetic_logs], out, smooth=10)
    assert written == [*figure_2, out / "fig5_ablations.png"]
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_wallclock_figure_draws_the_returns_against_wall_seconds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    logs = tmp_path / "logs"
    # Seed 0: 2 s per episode, returns -0.1 k at episode k (-0.05 t at its t = 2k seconds); seed 1: 3 s, returns -2.
    write_run(logs, "clwpo", "pistonball_5", 0, list(range(1, 31)))
    write_run(logs, "clwpo", "pistonball_5", 1, [20] * 30, seconds_per_episode=3.0)
    drawn: list[Figure] = []
    monkeypatch.setattr(Figure, "savefig", lambda figure, path, **kwargs: drawn.append(figure))
    out = tmp_path / "plots"
    assert make_plots([logs], out, smooth=1)[1] == out / "fig2_returns_wallclock.png"
    axes = drawn[1].axes[0]
    mean, seed_0, seed_1 = axes.lines  # the mean over seeds, then each seed's own line
    # Each seed's line is its episodes.csv: wall_seconds against team_return.
    np.testing.assert_allclose(seed_0.get_xdata(), 2.0 * np.arange(1, 31))
    np.testing.assert_allclose(seed_0.get_ydata(), -0.1 * np.arange(1, 31))
    np.testing.assert_allclose(seed_1.get_xdata(), 3.0 * np.arange(1, 31))
    # The mean runs where both seeds have returns: from seed 1's first episode end (3 s) to seed 0's last (60 s).
    seconds = mean.get_xdata()
    assert seconds[0] == pytest.approx(3.0) and seconds[-1] == pytest.approx(60.0) and np.all(np.diff(seconds) > 0)
    np.testing.assert_allclose(mean.get_ydata(), (-0.05 * seconds - 2.0) / 2)
    assert axes.get_xscale() == "log" and "(2 seeds)" in axes.get_legend().get_texts()[0].get_text()
    # The episode figure beside it keeps training episodes on its x axis.
    np.testing.assert_array_equal(drawn[0].axes[0].lines[0].get_xdata(), np.arange(1, 31))


def test_fig5_has_a_panel_per_ablation_group(synthetic_logs: Path) -> None:
    for algo in ("clwpo_seq_len_8", "clwpo_masac", "clwpo_image", "clwpo_k_10"):
        write_run(synthetic_logs, algo, "pistonball_5", 0, [35] * 50)
    write_run(synthetic_logs, "clwpo_rec_obs", "cooperative_pong", 0, [35] * 50)  # no pong panel but this one
    rows = ablation_panels(load_curves([synthetic_logs], smooth=5))
    # One row per task (paper order), panels in Fig. 5's order; each panel holds its arms and their base.
    assert [[panel.title for panel in row] for row in rows] == [
        ["(a) Representation, Cooperative Pong"],
        [
            "(a) Sequence length, Pistonball 5agents",
            "(b) Rollout length, Pistonball 5agents",
            "(c) Policy learning, Pistonball 5agents",
        ],
    ]
    pong, pistonball = rows
    assert set(pistonball[2].curves) == {"clwpo", "clwpo_image", "clwpo_masac"}
    assert set(pistonball[0].curves) == {"clwpo", "clwpo_seq_len_8"}
    assert pistonball[0].labels == {"clwpo": "CLWPO (default)"}
    assert set(pong[0].curves) == {"clwpo", "clwpo_rec_obs"}
