"""Experiments CLI: hyperparameters, run folders, resumable sweeps and checkpoints, the entry point."""

import gzip
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3 import PPO

from sb3_clwpo import CLWPO, make_vec_env
from sb3_clwpo.common.callbacks import EPISODE_LOG_FIELDS
from sb3_clwpo.common.evaluation import evaluate_team_policy
from sb3_clwpo.common.tasks import TASK_EPISODE_METRICS, TASKS
from sb3_clwpo.experiments.runs import checkpoint, folders
from sb3_clwpo.experiments.runs import train as train_module
from sb3_clwpo.experiments.runs.config import parse_overrides, resolve_hyperparams, split_hyperparams
from sb3_clwpo.experiments.runs.jobs import Job, JobResult
from sb3_clwpo.experiments.runs.local_backend import LocalBackend
from sb3_clwpo.experiments.runs.parameter_sharing import SharedPolicyEpisodeLogger, make_parameter_sharing_env
from sb3_clwpo.experiments.runs.sweep import load_sweep, run_sweep
from sb3_clwpo.experiments.runs.train import train
from tests.conftest import TINY_TRAIN
from tests.env_helpers import CATCHY_PURSUIT, ToyParallelEnv, fixed_actions

TINY = TINY_TRAIN


def as_overrides(hyperparams: dict) -> list[str]:
    """The ``--hyperparams`` strings of a mapping (flow YAML, as a user would type them)."""
    return [
        f"{key}:{yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()}"
        for key, value in hyperparams.items()
    ]


# --- hyperparameters ----------------------------------------------------------------------------------


def test_defaults_and_overrides_route_by_section() -> None:
    clwpo = resolve_hyperparams("clwpo", "pistonball_5")
    assert clwpo["env"] == {"n_envs": 4, "frame_stack": 2, "image_size": 64, "max_cycles": 125}
    assert (clwpo["buffer_size"], clwpo["learning_starts"], clwpo["batch_size"]) == (50_000, 5_000, 16)
    assert resolve_hyperparams("masac", "pistonball_5")["batch_size"] == 128
    assert resolve_hyperparams("masac", "cooperative_pong")["env"]["max_cycles"] == 900

    overrides = parse_overrides(
        [
            "n_envs:1",
            "max_cycles:15",
            "eval_freq:10",
            "learning_rate:1e-3",
            "train_freq:[1, episode]",
            "env.foo:bar",
            "policy_kwargs:{features_dim: 64}",
        ]
    )
    env, evaluation, algo = split_hyperparams(resolve_hyperparams("masac", "pistonball_5", overrides))
    assert env == {"n_envs": 1, "frame_stack": 2, "image_size": 64, "max_cycles": 15, "foo": "bar"}
    assert evaluation == {"eval_freq": 10, "n_eval_episodes": 4}
    assert algo["learning_rate"] == 1e-3 and isinstance(algo["learning_rate"], float)
    assert algo["train_freq"] == (1, "episode")  # a tuple, as SB3 needs
    assert algo["policy_kwargs"] == {"features_dim": 64}

    # Ablations pin their switch; overriding it would silently undo the ablation.
    assert resolve_hyperparams("clwpo_image", "pistonball_5")["model_free_weight"] == 0.0
    assert resolve_hyperparams("clwpo_rec_obs", "pistonball_5")["contrastive"] is False
    with pytest.raises(ValueError, match="pins"):
        resolve_hyperparams("clwpo_fixed_roll", "pistonball_5", {"rollout_length": "adaptive"})
    with pytest.raises(ValueError, match="key:value"):
        parse_overrides(["learning_rate"])
    # A value the shell cut short (unquoted brackets) names itself instead of raising yaml's ParserError.
    with pytest.raises(ValueError, match=r"value '\[2,' is not YAML .*quote it for the shell"):
        parse_overrides(["train_freq:[2,"])


# --- train ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["masac", "clwpo", "ppo"])
def test_train_writes_the_run_folder(tmp_path: Path, algo: str) -> None:
    path = train(algo, "pistonball_5", seed=1, episodes=3, hyperparams=as_overrides(TINY[algo]), log_folder=tmp_path)
    assert path == tmp_path / algo / "pistonball_5" / "seed_1"
    assert {p.name for p in path.iterdir()} == {
        "config.yml",
        "command.txt",
        "episodes.csv",
        "evaluations.npz",
        "model.zip",
        "tb",
        "done",
    }
    assert any(p.name.startswith("events.out.tfevents") for p in (path / "tb").iterdir())

    episodes = pd.read_csv(path / "episodes.csv")
    assert tuple(episodes.columns) == EPISODE_LOG_FIELDS
    assert list(episodes["episode"]) == [1, 2, 3]
    assert (episodes["steps"] <= 15).all()  # max_cycles
    np.testing.assert_array_equal(episodes["env_steps"], 5 * np.cumsum(episodes["steps"]))  # agent-steps, 5 agents, 1 copy
    assert episodes["wall_seconds"].is_monotonic_increasing

    config = yaml.safe_load((path / "config.yml").read_text())
    assert (config["algo"], config["task"], config["seed"], config["episodes"]) == (algo, "pistonball_5", 1, 3)
    assert config["hyperparams"]["env"] == {"n_envs": 1, "frame_stack": 2, "image_size": 36, "max_cycles": 15}
    # Defaults the yml file does not mention are recorded too.
    settings = config["effective_settings"]
    assert settings["gamma"] == 0.99
    if algo != "ppo":
        assert settings["learning_starts"] == TINY[algo]["learning_starts"]
    if algo == "clwpo":
        assert settings["seq_len"] == TINY["clwpo"]["seq_len"] and settings["rollout_length"] == "adaptive"
    command = (path / "command.txt").read_text()
    assert "-m sb3_clwpo.experiments train --algo " + algo in command and "max_cycles:15" in command
    evaluations = np.load(path / "evaluations.npz")
    assert evaluations["timesteps"][-1] == episodes["env_steps"].iloc[-1]  # the final model is always evaluated
    assert evaluations["results"].shape[1] == 1
    assert yaml.safe_load((path / "done").read_text())["episodes"] == 3

    # Two copies that finish on the same step (both hit max_cycles) still log exactly the episodes asked for.
    overrides = [*as_overrides(TINY[algo]), "n_envs:2"]
    two = train(algo, "pistonball_5", seed=2, episodes=3, hyperparams=overrides, log_folder=tmp_path)
    assert list(pd.read_csv(two / "episodes.csv")["episode"]) == [1, 2, 3]
    assert yaml.safe_load((two / "done").read_text())["episodes"] == 3

    # Finished: a second call leaves it as it is.
    mtime = (path / "done").stat().st_mtime_ns
    train(algo, "pistonball_5", seed=1, episodes=3, hyperparams=as_overrides(TINY[algo]), log_folder=tmp_path)
    assert (path / "done").stat().st_mtime_ns == mtime


def test_unknown_hyperparameter_is_named_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="lerning_rate"):
        train("masac", "pistonball_5", episodes=1, hyperparams=["lerning_rate:0.1"], log_folder=tmp_path)
    assert not any(tmp_path.iterdir())


def test_shared_policy_logger_builds_team_episodes_from_rewards_and_dones(tmp_path: Path) -> None:
    # 2 copies x 2 agents; copy 0 ends at step 2, copy 1 at step 3.
    model = SimpleNamespace(get_env=lambda: SimpleNamespace(num_envs=4), logger=None, num_timesteps=0)
    logger = SharedPolicyEpisodeLogger(str(tmp_path / "episodes.csv"), n_agents=2, max_episodes=2)
    logger.init_callback(model)  # type: ignore[arg-type]
    logger.on_training_start({}, {})
    steps = [([1, 3, 0, 0], [0, 0, 0, 0]), ([1, 1, 2, 2], [1, 1, 0, 0]), ([0, 0, 4, 4], [0, 0, 1, 1])]
    keep_going = []
    for t, (rewards, dones) in enumerate(steps, start=1):
        model.num_timesteps = 4 * t
        logger.update_locals({"rewards": np.array(rewards, dtype=np.float32), "dones": np.array(dones, dtype=bool)})
        keep_going.append(logger.on_step())
    logger.on_training_end()
    assert keep_going == [True, True, False]  # stops at max_episodes
    rows = pd.read_csv(tmp_path / "episodes.csv")
    assert list(rows["steps"]) == [2, 3]
    assert list(rows["team_return"]) == [3.0, 6.0]  # mean over agents: (2 + 4) / 2, (6 + 6) / 2
    assert list(rows["env_steps"]) == [8, 12]


# --- the parameter-sharing reference's env (SB3 PPO on SuperSuit's pipeline) ------------------------------

# 5-step pursuit episodes on a map where random moves catch evaders (tests/env_helpers.py).
SMALL_PURSUIT = {"max_cycles": 5, **CATCHY_PURSUIT}


@pytest.mark.parametrize(
    ("task", "kwargs", "shape", "dtype", "channels_last"),
    [
        # Gray 36x36 frames, 2 stacked, channels last: SB3 transposes images for CnnPolicy itself.
        ("pistonball_5", {"image_size": 36, "max_cycles": 5}, (36, 36, 2), np.uint8, True),
        # Pursuit's grid is no image: not gray, not resized; 2 stacked 7x7x3 views, channels first as make_vec_env's.
        ("pursuit", SMALL_PURSUIT, (6, 7, 7), np.float32, False),
    ],
)
def test_parameter_sharing_env_observes_what_make_vec_env_does(
    task: str, kwargs: dict, shape: tuple, dtype: type, channels_last: bool
) -> None:
    """The same frames, ends and team metrics as the evaluation env (a ``MultiAgentVecEnv``), over a reset."""
    env, n_agents = make_parameter_sharing_env(task, n_envs=2, seed=0, frame_stack=2, **kwargs)
    reference = make_vec_env(task, n_envs=2, seed=0, frame_stack=2, **kwargs)
    assert n_agents == reference.n_agents and env.num_envs == reference.num_envs
    assert (env.observation_space.shape, env.observation_space.dtype) == (shape, dtype)

    def as_reference(obs: np.ndarray) -> np.ndarray:
        return np.moveaxis(obs, -1, -3) if channels_last else obs

    np.testing.assert_array_equal(as_reference(env.reset()), reference.reset())
    caught = []
    for actions in fixed_actions(reference, 7):  # past the episode end of max_cycles 5, where SuperSuit resets
        obs, _, dones, infos = env.step(actions)
        expected_obs, _, expected_dones, expected_infos = reference.step(actions)
        np.testing.assert_array_equal(as_reference(obs), expected_obs)
        np.testing.assert_array_equal(dones, expected_dones)
        for index in np.flatnonzero(dones):
            terminal = as_reference(infos[index]["terminal_observation"])
            np.testing.assert_array_equal(terminal, expected_infos[index]["terminal_observation"])
        for copy in np.flatnonzero(dones[::n_agents]):
            # What SharedPolicyEpisodeLogger reads on the done step: the episode's final count, not the reset's.
            metrics = infos[copy * n_agents].get("team_metrics", {})
            record = expected_infos[copy * n_agents]["team_episode"]
            assert {name: metrics[name] for name in TASK_EPISODE_METRICS.get(task, ())} == {
                name: record[name] for name in TASK_EPISODE_METRICS.get(task, ())
            }
            caught += [metrics.get("evaders_caught", 0)]
    assert len(caught) == 2  # each copy ended once
    if task == "pursuit":
        assert max(caught) > 0
    env.close()
    reference.close()


def test_ppo_mlp_policy_learns_on_pursuit_and_takes_the_evaluation_frames() -> None:
    env, _ = make_parameter_sharing_env("pursuit", seed=0, frame_stack=2, **SMALL_PURSUIT)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, policy_kwargs={"net_arch": [32]}, seed=0)
    before = [parameter.detach().clone() for parameter in model.policy.parameters()]
    model.learn(2 * 16 * env.num_envs)  # two rollouts and updates
    assert model.num_timesteps == 2 * 16 * env.num_envs
    assert any(not th.equal(old, new) for old, new in zip(before, model.policy.parameters(), strict=True))
    # TeamEvalCallback evaluates it on make_vec_env's env: SB3 refuses observations of another layout.
    eval_env = make_vec_env("pursuit", seed=1, frame_stack=2, **SMALL_PURSUIT)
    _, lengths = evaluate_team_policy(model, eval_env, n_eval_episodes=1)
    assert lengths.tolist() == [5]
    env.close()
    eval_env.close()


def test_parameter_sharing_env_refuses_what_neither_pipeline_takes(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match=r"image_size=16: .* 36x36 SB3's CnnPolicy needs; pass image_size >= 36"):
        make_parameter_sharing_env("pistonball_5", image_size=16, max_cycles=5)

    def dict_toy() -> ToyParallelEnv:
        env = ToyParallelEnv()
        env._obs_spaces = {agent: spaces.Dict({"grid": space}) for agent, space in env._obs_spaces.items()}
        return env

    monkeypatch.setitem(TASKS, "dict_toy", dict_toy)
    with pytest.raises(ValueError, match=r"'dict_toy' has Dict.*use policy: MlpPolicy in hyperparams/ppo.yml"):
        make_parameter_sharing_env("dict_toy")
    # A flat vector is taken, stacked as make_vec_env stacks it (no channel axis to move).
    monkeypatch.setitem(TASKS, "vector_toy", ToyParallelEnv)
    env, _ = make_parameter_sharing_env("vector_toy", frame_stack=2)
    reference = make_vec_env(ToyParallelEnv, frame_stack=2)
    assert env.observation_space == reference.observation_space and env.observation_space.shape == (4,)
    env.close()
    reference.close()


def test_ppo_trains_on_pursuit_and_logs_the_evaders_caught(tmp_path: Path) -> None:
    assert resolve_hyperparams("ppo", "pursuit")["policy"] == "MlpPolicy"
    assert resolve_hyperparams("ppo", "pursuit")["env"]["max_cycles"] == 500
    # MlpPolicy's flatten extractor takes no features_dim; the tiny map catches evaders within 5 steps.
    tiny = {**TINY["ppo"], "policy_kwargs": {"net_arch": [32]}, "max_cycles": 5}
    tiny |= {f"env.{key}": value for key, value in CATCHY_PURSUIT.items()}
    path = train("ppo", "pursuit", seed=0, episodes=4, hyperparams=as_overrides(tiny), log_folder=tmp_path)
    assert folders.is_finished(path) and (path / "evaluations.npz").exists()
    assert yaml.safe_load((path / "config.yml").read_text())["hyperparams"]["policy"] == "MlpPolicy"
    episodes = pd.read_csv(path / "episodes.csv")
    assert tuple(episodes.columns) == (*EPISODE_LOG_FIELDS, "evaders_caught")
    assert list(episodes["episode"]) == [1, 2, 3, 4] and (episodes["steps"] == 5).all()
    caught = episodes["evaders_caught"]
    assert pd.api.types.is_integer_dtype(caught) and caught.between(0, CATCHY_PURSUIT["n_evaders"]).all()
    assert caught.max() > 0
    # More than one rollout of 16 steps: PPO updated the policy before the run ended.
    assert episodes["env_steps"].iloc[-1] > 16 * 6


# --- sweep ----------------------------------------------------------------------------------------------


class RecordingBackend:
    def __init__(self) -> None:
        self.jobs: list[Job] = []

    def run(self, jobs: Sequence[Job], log_folder: Path) -> list[JobResult]:
        self.jobs += jobs
        return [JobResult(job, 0, 0.0) for job in jobs]


def test_shipped_protocols() -> None:
    paper = load_sweep("paper")
    assert len(paper) == 5 * (7 * 4 + 5) and {job.episodes for job in paper} == {2000}
    table_ablations = {"clwpo_rec_obs", "clwpo_fixed_roll", "clwpo_image"}
    fig5_arms = {"clwpo_seq_len_8", "clwpo_seq_len_32", "clwpo_k_2", "clwpo_k_10", "clwpo_masac"}
    assert {job.algo for job in paper} == {"clwpo", "masac", "mappo", "mamba"} | table_ablations | fig5_arms
    assert {job.task for job in paper if job.algo in fig5_arms} == {"pistonball_6"}
    # Fig. 5 on a CPU budget: every arm of the paper's four panels, on pistonball_6.
    ablations = load_sweep("ablations")
    assert {job.algo for job in ablations} == {"clwpo", "clwpo_image", "clwpo_rec_obs"} | fig5_arms
    assert {job.task for job in ablations} == {"pistonball_6"} and {job.episodes for job in ablations} == {300}
    assert len(ablations) == 8 * 2
    cpu = load_sweep("cpu")
    assert len(cpu) == 3 * 4 * 5 and {job.algo for job in cpu} == {"clwpo", "masac", "ppo", "mappo", "mamba"}
    # The paper's four tasks; pursuit's 500-step episodes stop at 100, the others at the first Table 1 mark.
    episodes = {job.task: job.episodes for job in cpu}
    assert episodes == {"pistonball_5": 1000, "cooperative_pong": 1000, "pistonball_6": 1000, "pursuit": 100}
    assert len({(job.algo, job.task) for job in cpu}) == 4 * 5  # every algorithm on every task
    assert [job.seed for job in cpu] == sorted(job.seed for job in cpu)  # seed by seed
    # MAMBA runs at the protocol's CPU sizes, the others at their yml settings.
    cpu_mamba = {
        "batch_size": 8, "seq_len": 20, "imagination_batch_size": 64, "train_freq": [2, "episode"], "gradient_steps": 1,
        "world_model_gradient_steps": 1,
    }  # fmt: skip
    assert all(job.hyperparams == (cpu_mamba if job.algo == "mamba" else {}) for job in cpu)
    # The timing pilot is the cpu protocol's seed 0 on its first two tasks, at 300 episodes.
    piloted = [job for job in cpu if job.seed == 0 and job.task in ("pistonball_5", "cooperative_pong")]
    pilot = load_sweep("cpu_pilot")
    assert [(job.algo, job.task, job.seed) for job in pilot] == [(job.algo, job.task, job.seed) for job in piloted]
    assert {job.episodes for job in pilot} == {300}
    assert [job.hyperparams for job in pilot] == [job.hyperparams for job in piloted]


class Cut(Exception):
    """Stands for the machine going away in the middle of a run."""


@pytest.mark.parametrize(("algo", "moved"), [("clwpo", False), ("ppo", False), ("clwpo", True)])
def test_cut_off_run_resumes_from_its_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, algo: str, moved: bool
) -> None:
    save = checkpoint.RunCheckpoint.save

    def save_until_cut(self: checkpoint.RunCheckpoint) -> None:
        # Cut at the third episode's end, before its checkpoint: episode 3 is logged but not checkpointed.
        if self.counter.n_episodes >= 3:
            raise Cut
        save(self)

    overrides = as_overrides(TINY[algo])
    run = {"seed": 1, "episodes": 5, "hyperparams": overrides, "log_folder": tmp_path, "checkpoint_minutes": 1e-9}
    with monkeypatch.context() as patch:
        patch.setattr(checkpoint.RunCheckpoint, "save", save_until_cut)
        with pytest.raises(Cut):
            train(algo, "pistonball_5", **run)
    path = folders.run_dir(tmp_path, algo, "pistonball_5", 1)
    # A cut between the checkpoint's two renames leaves only the previous one: it is used.
    (path / "checkpoint").rename(path / "checkpoint.previous")
    state = checkpoint.load_checkpoint(path)
    assert state is not None and (state.episodes, state.resumes) == (2, 0) and not folders.is_finished(path)
    assert len(pd.read_csv(path / "episodes.csv")) == 3
    cut_rows = pd.read_csv(path / "episodes.csv").iloc[:2]
    assert state.timesteps == cut_rows["env_steps"].iloc[-1]
    # Another configuration of the same folder does not resume from it.
    config = yaml.safe_load((path / "config.yml").read_text())
    assert train_module._resumable(path, config, overwrite=False) is not None
    assert train_module._resumable(path, {**config, "episodes": 6}, overwrite=False) is None
    assert train_module._resumable(path, config, overwrite=True) is None
    folder = path / "checkpoint.previous"
    if algo == "clwpo":
        assert (folder / checkpoint.REPLAY_BUFFER).read_bytes()[:2] == b"\x1f\x8b"  # gzip's magic number
        # The replay buffer comes back, and the new envs' first observations start episodes in it.
        env = make_vec_env("pistonball_5", seed=0, n_envs=1, frame_stack=2, image_size=36, max_cycles=15)
        model = checkpoint.restore_model(CLWPO, path, env, seed=checkpoint.resumed_seed(1, 1))
        assert model._last_obs is None and model.num_timesteps == state.timesteps
        assert model.replay_buffer.size() > 0 and model.replay_buffer.needs_first_row.all()
        # A checkpoint from before the buffer was gzipped resumes the same.
        buffer = model.replay_buffer.observations.copy()
        (folder / checkpoint.REPLAY_BUFFER_UNCOMPRESSED).write_bytes(
            gzip.decompress((folder / checkpoint.REPLAY_BUFFER).read_bytes())
        )
        (folder / checkpoint.REPLAY_BUFFER).unlink()
        model = checkpoint.restore_model(CLWPO, path, env, seed=checkpoint.resumed_seed(1, 1))
        np.testing.assert_array_equal(model.replay_buffer.observations, buffer)
        env.close()
    before = pd.read_csv(path / "tb" / "progress.csv")
    before = before[before["time/total_timesteps"] <= state.timesteps].reset_index(drop=True)
    assert len(before) > 0
    if moved:
        # The run folder reaches another machine without its git-ignored tb/: the checkpoint carries the progress rows.
        shutil.rmtree(path / "tb")

    saved_at: list[int] = []

    def recorded_save(self: checkpoint.RunCheckpoint) -> None:
        saved_at.append(self.counter.n_episodes)
        save(self)

    with monkeypatch.context() as patch:
        patch.setattr(checkpoint.RunCheckpoint, "save", recorded_save)
        train(algo, "pistonball_5", **run)
    assert saved_at == [3, 4]  # at every episode end after the resume but the last, where training stops
    assert folders.is_finished(path) and not any((path / name).exists() for name in checkpoint.FOLDERS)
    done = yaml.safe_load((path / "done").read_text())
    assert (done["episodes"], done["resumes"]) == (5, 1)
    episodes = pd.read_csv(path / "episodes.csv")
    assert list(episodes["episode"]) == [1, 2, 3, 4, 5]
    pd.testing.assert_frame_equal(episodes.iloc[:2], cut_rows)  # what the checkpoint saw is kept as it was
    assert episodes["env_steps"].is_monotonic_increasing and episodes["wall_seconds"].is_monotonic_increasing
    assert episodes["env_steps"].iloc[2] > state.timesteps  # the resumed part counts on from the checkpoint
    assert done["wall_seconds"] >= episodes["wall_seconds"].iloc[-1] - 0.06  # 0.1 s and 0.01 s roundings
    # One progress.csv with both parts, the first cut at the checkpoint.
    assert [p.name for p in (path / "tb").glob("progress*.csv")] == ["progress.csv"]
    progress = pd.read_csv(path / "tb" / "progress.csv")
    assert progress["time/total_timesteps"].dropna().is_monotonic_increasing
    pd.testing.assert_frame_equal(progress.iloc[: len(before)][list(before.columns)], before, check_dtype=False)
    evaluations = np.load(path / "evaluations.npz")
    assert np.all(np.diff(evaluations["timesteps"]) > 0) and evaluations["timesteps"][-1] == episodes["env_steps"].iloc[-1]


def test_second_resume_from_the_same_checkpoint_keeps_the_rows_set_aside(tmp_path: Path) -> None:
    """A resume that stopped before its first checkpoint must not cost the rows the previous resume set aside."""

    def write(path: Path, timesteps: Sequence[int]) -> None:
        pd.DataFrame({"time/total_timesteps": timesteps, "train/loss": [t / 10 for t in timesteps]}).to_csv(path, index=False)

    tb = tmp_path / "tb"
    tb.mkdir()
    write(checkpoint.progress_part(tb, 0), [100, 200])  # the first run, up to the first checkpoint (300 steps)
    write(tb / "progress.csv", [400, 500, 600])  # the first resume, checkpointed at 500, cut at 600
    checkpoint.set_aside_progress(tb, 1, 500)  # the second resume...
    write(tb / "progress.csv", [550])  # ...is cut before it writes a checkpoint
    checkpoint.set_aside_progress(tb, 1, 500)  # the third resume, from the same checkpoint
    write(tb / "progress.csv", [600, 700])
    checkpoint.merge_progress(tb)
    merged = pd.read_csv(tb / "progress.csv")
    assert list(merged["time/total_timesteps"]) == [100, 200, 400, 500, 600, 700]
    assert list(tb.glob("progress.part*.csv")) == []


def test_checkpoint_arguments_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="checkpoint_minutes must be >= 0"):
        train("masac", "pistonball_5", episodes=1, log_folder=tmp_path, checkpoint_minutes=-1)


def test_sweep_skips_finished_runs_and_restarts_cut_off_ones(tmp_path: Path) -> None:
    sweep_file = tmp_path / "tiny.yml"
    sweep_file.write_text(
        yaml.safe_dump(
            {"episodes": 2, "seeds": [0, 1], "algos": ["masac"], "tasks": ["pistonball_5"], "hyperparams": TINY["masac"]}
        )
    )
    logs = tmp_path / "logs"
    jobs = load_sweep(sweep_file)
    assert [(job.algo, job.seed) for job in jobs] == [("masac", 0), ("masac", 1)]
    finished, cut_off = jobs[0].path(logs), jobs[1].path(logs)
    finished.mkdir(parents=True)
    (finished / "done").write_text("episodes: 2\n")
    mtime = (finished / "done").stat().st_mtime_ns
    cut_off.mkdir(parents=True)
    (cut_off / "episodes.csv").write_text("episode,steps,team_return,env_steps,wall_seconds\n1,15,0.0,75,1.0\n")

    results = run_sweep(jobs, logs, LocalBackend(env={"OMP_NUM_THREADS": "1"}))  # trains in a subprocess
    assert [(result.job.seed, result.returncode) for result in results] == [(1, 0)]
    assert (finished / "done").stat().st_mtime_ns == mtime and not (finished / "episodes.csv").exists()
    assert folders.is_finished(cut_off) and len(pd.read_csv(cut_off / "episodes.csv")) == 2

    backend = RecordingBackend()
    assert run_sweep(jobs, logs, backend) == [] and backend.jobs == []


def test_sweep_summary_counts_runs_that_resume(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep_file = tmp_path / "tiny.yml"
    sweep_file.write_text(yaml.safe_dump({"episodes": 2, "seeds": [0, 1, 2], "algos": ["masac"], "tasks": ["pistonball_5"]}))
    logs = tmp_path / "logs"
    jobs = load_sweep(sweep_file)
    with_checkpoint, without = jobs[0].path(logs), jobs[1].path(logs)
    (with_checkpoint / "checkpoint").mkdir(parents=True)
    (with_checkpoint / "checkpoint" / "state.yml").write_text("episodes: 1\n")
    without.mkdir(parents=True)
    assert run_sweep(jobs, logs, RecordingBackend(), dry_run=True) == []
    assert "3 to run (1 cut off, resuming from a checkpoint; 1 cut off before one, starting again)" in capsys.readouterr().out


def test_sweep_rejects_unknown_algorithms(tmp_path: Path) -> None:
    sweep_file = tmp_path / "bad.yml"
    sweep_file.write_text(yaml.safe_dump({"episodes": 2, "algos": ["qmix"], "tasks": ["pistonball_5"]}))
    with pytest.raises(ValueError, match="qmix"):
        load_sweep(sweep_file)


def test_module_entry_point_help() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "sb3_clwpo.experiments", "--help"], capture_output=True, text=True, check=True, timeout=60
    )
    assert all(command in result.stdout for command in ("train", "sweep", "table", "plot"))
