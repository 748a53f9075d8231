"""MultiAgentVecEnv (``common/vec_env.py``): the SuperSuit fixes, the layout and the VecEnv contract.

Small images and short episodes keep the file fast; every random choice is seeded.
"""

import gymnasium
import numpy as np
import pytest
import supersuit as ss
from pettingzoo.butterfly import pistonball_v6

from sb3_clwpo.common.tasks import TASKS
from sb3_clwpo.common.team_metrics import numeric_team_metrics
from sb3_clwpo.common.vec_env import MultiAgentLayout, MultiAgentVecEnv
from tests.conftest import tiny_env
from tests.env_helpers import (
    CATCHY_PURSUIT,
    POSSIBLE_AGENTS,
    STAY,
    ToyParallelEnv,
    assert_same_trajectory,
    fixed_actions,
    raw_supersuit,
    rollout,
    trajectories_differ,
)

# --- 1. seeding ---------------------------------------------------------------------------------


@pytest.mark.parametrize("how", ["seed_then_reset", "reset_seed", "make_seed"])
def test_same_seed_same_trajectory(make, how: str) -> None:
    def seeded_start(env: MultiAgentVecEnv) -> np.ndarray:
        if how == "seed_then_reset":
            env.seed(3)
            return env.reset()
        if how == "reset_seed":
            return env.reset(seed=3)
        return env.reset()

    kwargs = {"seed": 3} if how == "make_seed" else {}
    env_a, env_b = make(n_envs=2, max_cycles=30, **kwargs), make(n_envs=2, max_cycles=30, **kwargs)
    actions = fixed_actions(env_a, 15)
    np.testing.assert_array_equal(seeded_start(env_a), seeded_start(env_b))
    assert_same_trajectory(rollout(env_a, actions), rollout(env_b, actions))


def test_seed_forms_agree_and_different_seeds_differ(make) -> None:
    by_make = make(seed=3).reset()
    by_reset = make().reset(seed=3)
    np.testing.assert_array_equal(by_make, by_reset)

    env_a, env_b = make(max_cycles=30), make(max_cycles=30)
    start_a, start_b = env_a.reset(seed=3), env_b.reset(seed=4)
    assert not np.array_equal(start_a, start_b)  # the ball and the pistons start at random places
    actions = fixed_actions(env_a, 15)
    assert trajectories_differ(rollout(env_a, actions), rollout(env_b, actions))


def test_seed_is_used_by_the_next_reset_only(make) -> None:
    env = make(seed=3)
    first = env.reset()
    assert not np.array_equal(env.reset(), first)  # no re-seeding: a new random start
    np.testing.assert_array_equal(env.reset(seed=3), first)


def test_supersuit_sb3_wrapper_cannot_seed() -> None:
    """Documents the fix: SuperSuit's ``base_class="stable_baselines3"`` wrapper fails on both seeding forms."""
    venv = raw_supersuit()
    try:
        with pytest.raises(AttributeError, match="seed"):
            venv.seed(3)
        with pytest.raises(AttributeError, match="seed"):
            venv.reset(seed=3)
    finally:
        venv.close()


# --- 2. truncation ------------------------------------------------------------------------------


def test_time_limit_sets_truncated(make) -> None:
    max_cycles = 10
    env = make(n_envs=2, seed=2, max_cycles=max_cycles)  # copies get seeds 2 and 3: no early end under "stay"
    env.reset()
    stay = np.full(env.num_envs, STAY)
    for step in range(1, max_cycles + 1):
        _, _, dones, infos = env.step(stay)
        if step < max_cycles:
            assert not dones.any()
            assert not any("TimeLimit.truncated" in info for info in infos)
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is True for info in infos)
    assert all(info["terminal_observation"].shape == env.observation_space.shape for info in infos)

    # SuperSuit's SB3 wrapper ends the episode at the same step but never says it was a time limit.
    venv = raw_supersuit(max_cycles=max_cycles)
    try:
        venv.venv.reset(seed=2)  # the wrapper cannot seed: seed the gymnasium-level env under it
        for _ in range(max_cycles):
            _, _, raw_dones, raw_infos = venv.step(np.full(venv.num_envs, STAY))
        assert raw_dones.all()
        assert not any("TimeLimit.truncated" in info for info in raw_infos)
    finally:
        venv.close()


def _early_termination(make, max_cycles: int = 30) -> tuple[int, int]:
    """The first seed whose pistonball_5 episode under "stay" terminates before ``max_cycles``: (seed, length)."""
    env = make(max_cycles=max_cycles)
    stay = np.full(env.num_envs, STAY)
    for seed in range(20):
        env.reset(seed=seed)
        for step in range(1, max_cycles):
            if env.step(stay)[2].any():
                return seed, step
    raise AssertionError("no seed in range(20) terminates early")


def test_termination_is_not_truncation(make) -> None:
    seed, length = _early_termination(make)
    env = make(seed=seed, max_cycles=30)
    env.reset()
    stay = np.full(env.num_envs, STAY)
    for _ in range(length):
        _, _, dones, infos = env.step(stay)
    assert dones.all()  # a real termination, before the time limit
    assert all(info["TimeLimit.truncated"] is False for info in infos)

    # Termination on the last allowed step: both flags come from PettingZoo; termination wins.
    env = make(seed=seed, max_cycles=length)
    env.reset()
    for _ in range(length):
        _, _, dones, infos = env.step(stay)
    assert dones.all()
    assert all(info["TimeLimit.truncated"] is False for info in infos)


# --- 3. team-level episode info -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("task", "max_cycles", "seed", "n_steps", "action"),
    [
        ("pistonball_5", 10, 0, 25, None),  # copies end by time limit (or earlier)
        ("cooperative_pong", 40, 0, 45, 0),  # paddles that never move: copy 1 (seed 1) loses the ball at step 30
    ],
)
def test_one_team_episode_info_per_finished_copy(make, task: str, max_cycles: int, seed: int, n_steps: int, action) -> None:
    env = make(task, n_envs=2, seed=seed, max_cycles=max_cycles)
    n_copies, n_agents = env.n_copies, env.n_agents
    env.reset()
    actions = fixed_actions(env, n_steps) if action is None else np.full((n_steps, env.num_envs), action)
    returns = np.zeros((n_copies, n_agents), dtype=np.float64)
    lengths = np.zeros(n_copies, dtype=np.int64)
    finished: list[tuple[int, int]] = []
    for step_actions in actions:
        _, rewards, dones, infos = env.step(step_actions)
        returns += rewards.reshape(n_copies, n_agents)
        lengths += 1
        for copy in range(n_copies):
            first = copy * n_agents
            copy_infos = infos[first : first + n_agents]
            assert not any("episode" in info for info in copy_infos[1:])
            if not dones[first]:
                assert "episode" not in copy_infos[0]
                continue
            episode = copy_infos[0]["episode"]
            assert set(episode) == {"r", "l", "t"}
            assert episode["l"] == lengths[copy]
            assert episode["r"] == pytest.approx(returns[copy].mean(), rel=1e-6, abs=1e-6)
            finished.append((copy, int(lengths[copy])))
            returns[copy], lengths[copy] = 0.0, 0
    assert {copy for copy, _ in finished} == set(range(n_copies))
    if task == "cooperative_pong":
        assert any(length < max_cycles for _, length in finished)  # a terminated episode was counted too
        assert len({length for _, length in finished}) > 1  # copies are counted separately


@pytest.mark.parametrize(("n_envs", "num_cpus"), [(1, 0), (2, 2)])  # in this process; worker processes (compressed infos)
def test_finished_pursuit_copy_reports_its_evaders_caught(make, n_envs: int, num_cpus: int) -> None:
    max_cycles = 5
    env = make("pursuit", n_envs=n_envs, num_cpus=num_cpus, seed=0, max_cycles=max_cycles, **CATCHY_PURSUIT)
    n_copies, n_agents = env.n_copies, env.n_agents
    env.reset()
    actions = fixed_actions(env, 2 * max_cycles)  # two episodes of each copy
    records: list[list[dict]] = [[] for _ in range(n_copies)]
    for step_actions in actions:
        _, _, dones, infos = env.step(step_actions)
        for copy in np.flatnonzero(dones[::n_agents]):
            records[copy].append(infos[copy * n_agents]["team_episode"])
    # The same seeds (copy c: seed + c) and actions on the registry's env, counting its base env's caught evaders at
    # each episode end: the count of the episode's last step, not carried over from the previous episode.
    for copy in range(n_copies):
        plain = TASKS["pursuit"](max_cycles=max_cycles, **CATCHY_PURSUIT)
        plain.reset(seed=copy)
        expected = []
        for step_actions in actions[:, copy * n_agents : (copy + 1) * n_agents]:
            plain.step(dict(zip(plain.possible_agents, map(int, step_actions), strict=True)))
            if not plain.agents:
                expected.append(int(plain.unwrapped.env.evaders_gone.sum()))  # type: ignore[attr-defined]
                plain.reset()
        assert [record["evaders_caught"] for record in records[copy]] == expected
        assert all(set(record) == {"r", "l", "t", "evaders_caught"} for record in records[copy])
    assert any(record["evaders_caught"] > 0 for copy_records in records for record in copy_records)


def test_team_metrics_in_the_episode_record_are_numbers() -> None:
    info = {"team_metrics": {"caught": np.int64(3), "share": np.float32(0.5), "note": "x", "won": True}}
    metrics = numeric_team_metrics(info)
    assert metrics == {"caught": 3, "share": 0.5, "won": 1} and type(metrics["caught"]) is int
    assert numeric_team_metrics({}) == {}
    with pytest.raises(ValueError, match="clash"):
        numeric_team_metrics({"team_metrics": {"r": 1.0}})  # would overwrite the team return


# --- 4. seeds across worker processes -----------------------------------------------------------


def test_worker_processes_get_distinct_seeds(make) -> None:
    in_process = make(n_envs=3, num_cpus=0, seed=5, max_cycles=30)
    workers = make(n_envs=3, num_cpus=2, seed=5, max_cycles=30)  # worker 0 holds copies 0 and 1, worker 1 copy 2
    start = workers.reset()
    np.testing.assert_array_equal(start, in_process.reset())
    actions = fixed_actions(workers, 5)
    trajectory = rollout(workers, actions)
    assert_same_trajectory(trajectory, rollout(in_process, actions))
    for obs in (start, trajectory[-1][0]):
        copies = obs.reshape(3, workers.n_agents, -1)
        assert all(not np.array_equal(copies[i], copies[j]) for i, j in [(0, 1), (0, 2), (1, 2)])

    # Re-seeding a running multi-process env reproduces the start.
    np.testing.assert_array_equal(workers.reset(seed=5), start)

    # SuperSuit alone seeds worker p with seed + p, so copy 2 (worker 1) repeats copy 1 (worker 0, second copy).
    venv = raw_supersuit(n_envs=3, num_cpus=2, base_class="gymnasium")
    try:
        raw_copies = venv.reset(seed=5)[0].reshape(3, workers.n_agents, -1)
        np.testing.assert_array_equal(raw_copies[1], raw_copies[2])
    finally:
        venv.close()


@pytest.mark.parametrize(("num_cpus", "seed"), [(0, None), (0, 3), (2, None), (2, 3)])
def test_reset_infos_one_dict_per_env(make, num_cpus: int, seed: int | None) -> None:
    env = make(n_envs=2, num_cpus=num_cpus, seed=seed, max_cycles=10)
    env.reset()
    assert len(env.reset_infos) == env.num_envs
    assert all(isinstance(info, dict) for info in env.reset_infos)


# --- 5. team-level done -------------------------------------------------------------------------


def test_done_is_team_level(make) -> None:
    env = make(n_envs=3, seed=0, max_cycles=10)
    env.reset()
    any_done = False
    for step_actions in fixed_actions(env, 25):
        dones = env.step(step_actions)[2].reshape(env.n_copies, env.n_agents)
        assert (dones == dones[:, :1]).all()
        any_done |= bool(dones.any())
    assert any_done


def test_done_waits_for_the_whole_team(make) -> None:
    env = make(lambda: ToyParallelEnv(episode_len=4, agent_0_ends_at=2))
    env.reset()
    dones = [env.step(np.zeros(env.num_envs, dtype=np.int64))[2] for _ in range(4)]
    np.testing.assert_array_equal(np.stack(dones), [[False, False]] * 3 + [[True, True]])
    # Without the fix, agent 0 would be "done" on its own from step 2 on:
    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(ToyParallelEnv(episode_len=4, agent_0_ends_at=2)), 1, base_class="stable_baselines3"
    )
    try:
        venv.reset()
        raw_dones = [venv.step(np.zeros(2, dtype=np.int64))[2] for _ in range(2)]
        np.testing.assert_array_equal(np.stack(raw_dones), [[False, False], [True, False]])
    finally:
        venv.close()


# --- 6. layout ----------------------------------------------------------------------------------


def test_layout(make) -> None:
    env = make(n_envs=2)
    expected_agents = tuple(pistonball_v6.parallel_env(n_pistons=5).possible_agents)
    assert (env.n_agents, env.n_copies, env.num_envs) == (5, 2, 10)
    assert env.agent_ids == expected_agents == tuple(POSSIBLE_AGENTS["pistonball_5"])
    layout = env.layout()
    assert isinstance(layout, MultiAgentLayout)
    assert layout == ("pistonball_5", 5, 2, expected_agents, env.observation_space, env.action_space)
    assert (layout.task, layout.n_agents, layout.n_copies, layout.agent_ids) == ("pistonball_5", 5, 2, expected_agents)
    assert layout.observation_space == env.observation_space
    assert layout.action_space == env.action_space


def test_flat_order_is_copy_major(make) -> None:
    two_copies = make(n_envs=2, seed=7, image_size=36).reset()
    copy_0 = make(seed=7, image_size=36).reset()
    copy_1 = make(seed=8, image_size=36).reset()
    np.testing.assert_array_equal(two_copies[:5], copy_0)
    np.testing.assert_array_equal(two_copies[5:], copy_1)
    # The comparison pins agents, not only copies: agents see different slices, and the two copies differ per agent.
    assert not np.array_equal(copy_0[0], copy_0[4])
    assert all(not np.array_equal(copy_0[a], copy_1[a]) for a in range(5))


@pytest.mark.parametrize(
    ("task", "kwargs", "expected"),
    [
        ("pistonball_5", {}, 125),
        ("pistonball_5", {"max_cycles": 17}, 17),
        ("cooperative_pong", {}, 900),
        ("pursuit", {}, 500),
    ],
)
def test_max_episode_steps(make, task: str, kwargs: dict, expected: int) -> None:
    assert make(task, **kwargs).max_episode_steps == expected


def test_vec_env_contract_reaches_the_per_copy_envs() -> None:
    # SB3's indices semantics (None: all, an int, a list) over flat indices copy * n_agents + agent; the agents of
    # one copy share its PettingZoo env, so set_attr and env_method act once per copy.
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    env = tiny_env(n_envs=2)  # 2 copies x 5 pistons
    assert env.get_attr("max_cycles") == [15] * 10 and env.get_attr("max_cycles", 3) == [15]
    env.set_attr("max_cycles", 7, indices=[5])  # copy 1 only
    assert env.get_attr("max_cycles") == [15] * 5 + [7] * 5
    assert [e.par_env.unwrapped.max_cycles for e in env.venv.vec_envs] == [15, 7]
    calls: list[int] = []
    for copy, vec in enumerate(env.venv.vec_envs):
        vec.par_env.unwrapped.count_call = lambda copy=copy: calls.append(copy) or copy
    assert env.env_method("count_call", indices=[0, 1, 9]) == [0, 0, 1]
    assert calls == [0, 1]  # once per copy, not once per agent
    assert env.env_is_wrapped(OrderEnforcingWrapper, [0, 9]) == [True, True]
    assert env.env_is_wrapped(gymnasium.Wrapper) == [False] * 10
    with pytest.raises(AttributeError, match="no_such_attribute"):
        env.get_attr("no_such_attribute")
