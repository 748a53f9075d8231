"""
Agents that leave mid-episode (e.g. ``knights_archers_zombies_v11``), kept in the team until it ends.

SuperSuit's vectoriser needs every possible agent in every step (it raises "MarkovVectorEnv does not support
environments with varying numbers of active agents"), and SuperSuit's own ``black_death_v3`` reports a done
for every agent at every step and ends the team only when all agents are both terminated and truncated. Here,
as a PettingZoo parallel wrapper placed first in ``make_vec_env``'s pipeline:

- an agent that has left gets a blank (all-zero) observation and reward 0, and its actions are not sent to the
  env; its infos say ``"active": False`` (``True`` while it acts);
- an agent's own termination does not end the team's episode: the episode ends when the env has no agents left
  (or every agent that acted is done), and then every agent reports the team's end (terminated if any of the
  last agents was, otherwise truncated, as a time limit), so ``MultiAgentVecEnv``'s team-level ``done`` stays right;
- for envs whose agents never leave it changes nothing but adding ``"active": True``.

Team statistics: an agent's return stops growing when it leaves (its later rewards are 0); the team return is the
mean over all agents, as for every task.
"""

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper


class KeepDepartedAgents(BaseParallelWrapper):
    """
    Keep every possible agent in the step dicts until the whole team's episode ends (see the module docstring).

    :param env: A PettingZoo ``ParallelEnv`` with ``Box`` observations
    """

    def __init__(self, env: ParallelEnv) -> None:
        super().__init__(env)
        self.possible_agents = list(env.possible_agents)
        space = env.observation_space(self.possible_agents[0])
        if not isinstance(space, spaces.Box):
            raise TypeError(f"Agents that leave need Box observations (a blank one is all zeros), got {space}.")
        self._blank = np.zeros(space.shape, dtype=space.dtype)
        self.agents = list(self.possible_agents)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        live = set(self.env.agents)
        return (
            {agent: obs.get(agent, self._blank) for agent in self.agents},
            {agent: {**infos.get(agent, {}), "active": agent in live} for agent in self.agents},
        )

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        acting = list(self.env.agents)
        obs, rewards, terms, truncs, infos = self.env.step({agent: actions[agent] for agent in acting})
        live = set(self.env.agents)
        ended = {agent for agent in acting if terms.get(agent, False) or truncs.get(agent, False)}
        # Over when no agent is left, or when every agent that acted is done (some envs keep done agents listed).
        team_over = not live or ended == set(acting)
        # As MultiAgentVecEnv reads a team's end: a termination of any last agent wins over a time limit.
        terminated = team_over and any(bool(terms.get(agent, False)) for agent in acting)
        truncated = team_over and not terminated
        # At the team's end SuperSuit keeps each agent's last observation as its terminal one: the real ones then.
        shown = set(self.agents) if team_over else live
        out_obs = {agent: obs.get(agent, self._blank) if agent in shown else self._blank for agent in self.agents}
        out_rewards = {agent: float(rewards.get(agent, 0.0)) for agent in self.agents}
        out_infos = {agent: {**infos.get(agent, {}), "active": agent in live} for agent in self.agents}
        out_terms = dict.fromkeys(self.agents, terminated)
        out_truncs = dict.fromkeys(self.agents, truncated)
        if team_over:
            self.agents = []
        return out_obs, out_rewards, out_terms, out_truncs, out_infos
