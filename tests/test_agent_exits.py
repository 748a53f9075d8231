"""Agents that leave mid-episode: ``KeepDepartedAgents`` and the algorithms on such an env."""

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

from sb3_clwpo import CLWPO, MASAC, make_vec_env
from sb3_clwpo.common.agent_exits import KeepDepartedAgents
from tests.conftest import TINY_CLWPO, TINY_MASAC


class LeavingTeamEnv(ParallelEnv):
    """Three agents; ``b`` terminates after step 2, ``c`` after step 3, ``a`` is truncated at ``max_cycles``."""

    metadata = {"name": "leaving_team_v0", "render_modes": []}

    def __init__(self, max_cycles: int = 5, a_terminates: bool = False) -> None:
        self.possible_agents = ["a", "b", "c"]
        self.max_cycles, self.a_terminates = max_cycles, a_terminates
        self.leave_at = {"b": 2, "c": 3, "a": max_cycles}
        self.render_mode = None

    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(0.0, 10.0, (3,), np.float32)

    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(2)

    def _obs(self, agent: str) -> np.ndarray:
        return np.full(3, 1.0 + self._t, dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.agents, self._t = list(self.possible_agents), 0
        return {agent: self._obs(agent) for agent in self.agents}, {agent: {} for agent in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        assert set(actions) == set(self.agents), "actions for agents that left were sent"
        self._t += 1
        ending = {agent for agent in self.agents if self.leave_at[agent] == self._t}
        obs = {agent: self._obs(agent) for agent in self.agents}
        rewards = dict.fromkeys(self.agents, 1.0)
        terms = {agent: agent in ending and (agent != "a" or self.a_terminates) for agent in self.agents}
        truncs = {agent: agent == "a" and agent in ending and not self.a_terminates for agent in self.agents}
        infos: dict[str, dict] = {agent: {} for agent in self.agents}
        self.agents = [agent for agent in self.agents if agent not in ending]
        return obs, rewards, terms, truncs, infos


def test_departed_agents_stay_blank_until_the_team_ends() -> None:
    env = KeepDepartedAgents(LeavingTeamEnv(max_cycles=5))
    obs, infos = env.reset(seed=0)
    assert list(obs) == ["a", "b", "c"] and all(info["active"] for info in infos.values())
    actions = dict.fromkeys(env.possible_agents, 0)
    active, rewards = [], []
    for t in range(1, 6):
        obs, rew, terms, truncs, infos = env.step(actions)
        assert list(obs) == ["a", "b", "c"]
        active.append([infos[agent]["active"] for agent in "abc"])
        rewards.append([rew[agent] for agent in "abc"])
        if t < 5:
            assert not any(terms.values()) and not any(truncs.values())  # one agent's end is not the team's
            for agent in "bc":
                if not infos[agent]["active"]:
                    np.testing.assert_array_equal(obs[agent], np.zeros(3, np.float32))
    # b leaves after step 2, c after step 3; the team ends at step 5 on a's time limit: truncated for everyone.
    assert active == [[True, True, True], [True, False, True], [True, False, False], [True, False, False],
                      [False, False, False]]  # fmt: skip
    assert rewards == [[1, 1, 1], [1, 1, 1], [1, 0, 1], [1, 0, 0], [1, 0, 0]]
    assert all(truncs.values()) and not any(terms.values()) and env.agents == []
    np.testing.assert_array_equal(obs["a"], np.full(3, 6.0, np.float32))  # the real last observation


def test_the_team_terminates_when_its_last_agent_terminates() -> None:
    env = KeepDepartedAgents(LeavingTeamEnv(max_cycles=4, a_terminates=True))
    env.reset()
    for _ in range(4):
        _, _, terms, truncs, _ = env.step(dict.fromkeys(env.possible_agents, 1))
    assert all(terms.values()) and not any(truncs.values())


def test_make_vec_env_runs_an_env_whose_agents_leave() -> None:
    env = make_vec_env(lambda: LeavingTeamEnv(max_cycles=5), n_envs=2, seed=0)
    env.reset()
    lengths, returns = [], []
    for _ in range(10):
        _, _, dones, infos = env.step(np.zeros(env.num_envs, dtype=np.int64))
        assert dones.reshape(2, 3).all(axis=1).tolist() == dones.reshape(2, 3).any(axis=1).tolist()
        for info in infos:
            if "team_episode" in info:
                lengths.append(info["team_episode"]["l"])
                returns.append(info["team_episode"]["r"])
    # Returns: a 5, b 2, c 3 -> the team's mean 10 / 3, per episode; two copies, two episodes each.
    assert lengths == [5] * 4
    assert returns == pytest.approx([10 / 3] * 4)


@pytest.mark.parametrize(("model_class", "kwargs"), [(MASAC, TINY_MASAC), (CLWPO, {**TINY_CLWPO, "seq_len": 4})])
def test_algorithms_learn_on_an_env_whose_agents_leave(model_class, kwargs) -> None:
    env = make_vec_env(lambda: LeavingTeamEnv(max_cycles=5), n_envs=2, seed=0)
    model = model_class("MlpPolicy", env, seed=0, **kwargs).learn(300)
    assert len(model.ep_info_buffer) == 300 // (5 * 3 * 2) * 2


def test_the_buffer_records_which_agents_act() -> None:
    env = make_vec_env(lambda: LeavingTeamEnv(max_cycles=5), n_envs=1, seed=0)
    model = MASAC("MlpPolicy", env, seed=0, **{**TINY_MASAC, "learning_starts": 1000}).learn(15)
    buffer = model.replay_buffer
    # Rows: reset (all act), then the observations after steps 1..5 (b gone after 2, c after 3, the team ends at 5).
    active = buffer.active[: buffer.pos_per_copy[0], 0].tolist()
    assert active == [[True] * 3, [True] * 3, [True, False, True], [True, False, False], [True, False, False],
                      [True] * 3]  # fmt: skip
    sample = buffer.sample(2, seq_len=6)
    assert sample.active.shape == (2, 6, 3) and set(sample.active.unique().tolist()) == {0.0, 1.0}


def _perturbed(data, agent: int, field: str):
    value = getattr(data, field).clone()
    value[:, :, agent] = value[:, :, agent] + 1 if value.dtype.is_floating_point else 1 - value[:, :, agent]
    return data._replace(**{field: value})


@pytest.mark.parametrize(
    ("model_class", "kwargs", "field", "key"),
    [
        (MASAC, TINY_MASAC, "rewards", "train/critic_loss"),
        (MASAC, TINY_MASAC, "rewards", "train/actor_loss"),
        (CLWPO, {**TINY_CLWPO, "seq_len": 4}, "rewards", "train/critic_loss"),
        (CLWPO, {**TINY_CLWPO, "seq_len": 4}, "actions", "teammates/loss"),
    ],
)
def test_departed_agents_are_masked_out_of_the_losses(model_class, kwargs, field: str, key: str) -> None:
    import copy

    import torch as th

    env = make_vec_env(lambda: LeavingTeamEnv(max_cycles=5), n_envs=2, seed=0)
    model = model_class("MlpPolicy", env, seed=0, **kwargs).learn(120)
    data = model.replay_buffer.sample(8, seq_len=model.seq_len)
    gone = data._replace(active=th.cat([data.active[..., :1], th.zeros_like(data.active[..., 1:])], dim=-1))
    # Each update starts from the same parameters, optimizer states and random stream.
    optimizers = [o for o in vars(model.policy).values() if isinstance(o, th.optim.Optimizer)]
    optimizers += [model.ent_coef_optimizer]
    snapshot = copy.deepcopy(
        (model.policy.state_dict(), [o.state_dict() for o in optimizers], model.log_ent_coef.detach().clone())
    )

    def update(batch) -> float:
        model.policy.load_state_dict(snapshot[0])
        for optimizer, state in zip(optimizers, snapshot[1], strict=True):
            optimizer.load_state_dict(copy.deepcopy(state))  # it keeps the given tensors and steps them in place
        with th.no_grad():
            model.log_ent_coef.copy_(snapshot[2])
        th.manual_seed(0)
        return model._update(batch)[key]

    assert update(gone) == pytest.approx(update(_perturbed(gone, 2, field)), rel=1e-6)
    # ... while the same change does move it when the agent acts.
    assert update(data) != pytest.approx(update(_perturbed(data, 2, field)), rel=1e-6)
