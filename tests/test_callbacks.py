"""
The episode logs: their training clock counts only time inside learn() and continues across learn() calls; their
CSV gets a task's team metric columns (pursuit's evaders caught), also when a resumed run appends to it.
"""

import csv
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

from sb3_clwpo.common import callbacks
from sb3_clwpo.common.callbacks import EPISODE_LOG_FIELDS, EpisodeLog, TeamEpisodeLogger, TrainingClock
from sb3_clwpo.common.env_util import make_vec_env
from sb3_clwpo.common.tasks import TASK_EPISODE_METRICS
from sb3_clwpo.experiments.runs.checkpoint import truncate_episode_log
from sb3_clwpo.experiments.runs.folders import load_episodes
from sb3_clwpo.experiments.runs.parameter_sharing import SharedPolicyEpisodeLogger
from tests.env_helpers import CATCHY_PURSUIT, fixed_actions


def test_training_clock_counts_training_time_only(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(callbacks.time, "time", lambda: now[0])
    clock = TrainingClock()
    assert clock.elapsed_seconds == 0.0
    clock.start()
    now[0] = 103.0
    assert clock.elapsed_seconds == 3.0
    clock.start()  # a second start (another learn() callback event) does not restart the count
    clock.stop()
    now[0] = 200.0  # between learn() calls: not counted
    assert clock.elapsed_seconds == 3.0
    clock.start()
    now[0] = 202.5
    assert clock.elapsed_seconds == 5.5
    # A run resumed from a checkpoint continues from the checkpoint's count, while running or not.
    clock.elapsed_seconds = 40.0
    now[0] = 203.5
    assert clock.elapsed_seconds == 41.0
    clock.stop()
    resumed = TrainingClock()
    resumed.elapsed_seconds = 41.0
    resumed.start()
    now[0] = 205.5
    assert resumed.elapsed_seconds == 43.0


# --- the episode log's team metric columns ----------------------------------------------------------------------

METRIC = ("evaders_caught",)
HEADER = "episode,steps,team_return,env_steps,wall_seconds,evaders_caught"


def fake_model(num_envs: int) -> SimpleNamespace:
    """What a callback reads of its model: the env's size and the step count (set by ``feed``)."""
    return SimpleNamespace(get_env=lambda: SimpleNamespace(num_envs=num_envs), logger=None, num_timesteps=0)


def feed(callback: BaseCallback, num_envs: int, steps: list[dict[str, Any]]) -> None:
    """One learn() of ``callback``: each step's locals, with 10 env steps per step."""
    model = fake_model(num_envs)
    callback.init_callback(model)  # type: ignore[arg-type]
    callback.on_training_start({}, {})
    for t, step_locals in enumerate(steps, start=1):
        model.num_timesteps = 10 * t
        callback.update_locals(step_locals)
        callback.on_step()
    callback.on_training_end()


def record(steps: int, team_return: float, caught: int | None = None) -> dict[str, Any]:
    """The info of a finished copy's first agent, as MultiAgentVecEnv writes it."""
    episode = {"r": team_return, "l": steps, "t": 0.0, **({} if caught is None else {"evaders_caught": caught})}
    return {"team_episode": episode}


def cells(path: Path) -> list[list[str]]:
    """The rows of a CSV, without its wall-clock column (it depends on time)."""
    return [row[:4] + row[5:] for row in csv.reader(path.read_text().splitlines()[1:])]


def test_team_logger_writes_the_metric_columns_and_a_resumed_log_appends(tmp_path: Path) -> None:
    path = tmp_path / "run" / "episodes.csv"
    logger = TeamEpisodeLogger(str(path), extra_fields=METRIC)
    feed(logger, 2, [{"infos": [record(5, -0.5, 3), {}]}, {"infos": [{}, {}]}, {"infos": [record(4, 1.25, 7), {}]}])
    logger.log.close()
    assert path.read_text().splitlines()[0] == HEADER
    assert cells(path) == [["1", "5", "-0.5", "10", "3"], ["2", "4", "1.25", "30", "7"]]
    # Resumed from a checkpoint at episode 1: the log keeps its header and that row, and the new logger appends.
    truncate_episode_log(path, 1)
    resumed = TeamEpisodeLogger(str(path), extra_fields=METRIC)
    resumed.n_episodes = 1
    feed(resumed, 2, [{"infos": [record(6, 2.0, 9), {}]}])
    resumed.log.close()
    assert [line for line in path.read_text().splitlines() if line.startswith("episode")] == [HEADER]
    assert cells(path) == [["1", "5", "-0.5", "10", "3"], ["2", "6", "2", "10", "9"]]
    episodes = load_episodes(path)
    np.testing.assert_array_equal(episodes.steps, [5, 6])
    assert list(episodes.extras) == ["evaders_caught"]
    np.testing.assert_array_equal(episodes.extras["evaders_caught"], [3, 9])


def test_a_missing_metric_is_nan_and_the_row_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    logger = TeamEpisodeLogger(str(path), extra_fields=METRIC)
    with pytest.warns(UserWarning, match="no team metric 'evaders_caught'"):
        feed(logger, 1, [{"infos": [record(5, 1.0)]}])
    logger.log.close()
    assert cells(path) == [["1", "5", "1", "10", "nan"]]  # never an empty cell, which load_episodes would drop
    episodes = load_episodes(path)
    assert episodes.steps.tolist() == [5.0] and np.isnan(episodes.extras["evaders_caught"]).all()


def test_resuming_a_log_without_the_metric_column_keeps_its_columns(tmp_path: Path) -> None:
    # A run begun before its task reported the metric: appending six cells under five names would make
    # load_episodes skip every new row, so the rows follow the file's header, with a warning.
    path = tmp_path / "episodes.csv"
    path.write_text(",".join(EPISODE_LOG_FIELDS) + "\n1,5,1,10,1.00\n")
    logger = TeamEpisodeLogger(str(path), extra_fields=METRIC)
    logger.n_episodes = 1
    with pytest.warns(UserWarning, match="no columns for \\['evaders_caught'\\]"):
        feed(logger, 1, [{"infos": [record(6, 2.0, 4)]}])
    logger.log.close()
    episodes = load_episodes(path)
    assert episodes.steps.tolist() == [5.0, 6.0] and dict(episodes.extras) == {}
    # A column the log cannot fill is an error, before anything is written.
    path.write_text(HEADER.replace("evaders_caught", "goals") + "\n")
    with pytest.raises(ValueError, match="cannot append"):
        EpisodeLog(str(path), METRIC).open()
    assert path.read_text().count("\n") == 1


def test_shared_policy_logger_reads_the_metric_of_the_finished_copys_first_agent(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    logger = SharedPolicyEpisodeLogger(str(path), n_agents=2, extra_fields=METRIC)

    def infos(*caught: int) -> list[dict[str, Any]]:
        return [{"team_metrics": {"evaders_caught": n}} for n in caught]

    # 2 copies x 2 agents: copy 1 ends at step 1 (caught 4), copy 0 at step 2 (caught 6, return (4 + 2) / 2);
    # the infos of the copy still running differ, so reading the wrong agent fails.
    steps = [
        {"rewards": np.array([1, 1, 2, 2.0]), "dones": np.array([0, 0, 1, 1], bool), "infos": infos(9, 9, 4, 4)},
        {"rewards": np.array([3, 1, 0, 0.0]), "dones": np.array([1, 1, 0, 0], bool), "infos": infos(6, 6, 1, 1)},
    ]
    feed(logger, 4, steps)
    assert path.read_text().splitlines()[0] == HEADER
    assert cells(path) == [["1", "1", "2", "10", "4"], ["2", "2", "3", "20", "6"]]


def test_pursuit_episodes_reach_the_log_with_their_evaders_caught(tmp_path: Path) -> None:
    # End to end without training: make_vec_env's records, through the logger, into episodes.csv.
    env = make_vec_env("pursuit", n_envs=1, seed=0, max_cycles=5, **CATCHY_PURSUIT)
    path = tmp_path / "episodes.csv"
    logger = TeamEpisodeLogger(str(path), extra_fields=TASK_EPISODE_METRICS["pursuit"])
    env.reset()
    steps, caught = [], []
    for actions in fixed_actions(env, 10):
        infos = env.step(actions)[3]
        steps.append({"infos": infos})
        caught += [info["team_episode"]["evaders_caught"] for info in infos if "team_episode" in info]
    env.close()
    feed(logger, env.num_envs, steps)
    logger.log.close()
    episodes = load_episodes(path)
    assert episodes.steps.tolist() == [5.0, 5.0] and len(caught) == 2 and max(caught) > 0
    np.testing.assert_array_equal(episodes.extras["evaders_caught"], caught)
