"""
What single realised returns allow a critic: the return ceiling that ``probe`` reports (its section 4).

``corr(Q, G)`` compares a critic with one realised return ``G_t = sum_k gamma^k r_{t+1+k}``, a noisy sample of
what the critic estimates, ``mu_t = E[G_t | history_t, a_t]``: the policy samples its later actions (and a game
may draw random events), so no critic reaches 1. The best any function of the history and the action reaches is
``sqrt(Var mu / Var G)``, the *ceiling*; a probe target for ``corr(Q, G)`` above it cannot be met.

To measure it, ``return_ceiling`` plays trunk episodes, each from a reset of the probe's env copy with its own
seed; draws ``states`` of their steps at random (uniformly, as section 1 weighs every step alike); rebuilds each
drawn state once per continuation by resetting with the trunk's seed and replaying the trunk's actions (the tasks
are deterministic given the seed and the actions; the rebuilt observation is checked against the trunk's); takes
the trunk's action ``a_t`` there; and lets the policy go on from the trunk's recurrent state with its own sampling,
until the episode ends or ``gamma^k`` falls below ``TAIL``. The continuations step in lockstep, one batched
``predict`` per step. The trunk's own return is one more sample, so each state has ``continuations + 1`` returns
(it is not cut at ``TAIL``: the two differ by less than ``TAIL`` times the largest return, far below their noise).

With ``K`` states and ``M`` returns each, per agent (a one-way analysis of variance):

    W = mean_k var_m G_km                      within a state: the return's own noise
    B = var_k (mean_m G_km) - W / M            between states: the variance of mu
    ceiling = sqrt(B / (B + W))                the best corr(f(history, a), G)
    corr(Q, mu) = cov_k(Q_k, mean_m G_km) / sqrt(var_k(Q_k) B)

the last the critic's correlation with what it estimates, the returns' noise taken out (the noise is independent
of Q, so ``cov(Q, mean_m G) = cov(Q, mu)``); with few states it can exceed 1 by sampling error.
"""

from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_clwpo.common.vec_env import MultiAgentVecEnv
from sb3_clwpo.experiments.probe.play import Episode, PolicyState, discounted_returns, play, probe_env

TAIL = 1e-3  # continuations stop once gamma^k is below this: the rest of the return weighs less
DEFAULT_STATES, DEFAULT_CONTINUATIONS = 32, 2
CHUNK = 64  # continuations that run at once (env copies held in memory)
STATES_PER_EPISODE = 4  # trunk episodes are played until there are states / 4 of them (and >= states steps)
TRUNK_SEED_OFFSET = 1_000  # trunk episodes use seeds apart from the probe's own episodes


class Branches(NamedTuple):
    """The returns of the drawn states: the trunk's and its continuations', with the critic's Q there."""

    returns: np.ndarray  # (K, M, n) G_t of each return sample, the trunk's first
    q: np.ndarray  # (K, n) the first critic's Q(s_t, a_t) of the trunk's actions
    trunk_episodes: int
    env_steps: int  # team steps the continuations and their rebuilds took


def ceiling_stats(returns: np.ndarray, q: np.ndarray) -> dict[str, np.ndarray]:
    """
    The variance decomposition of the module docstring, per agent.

    :param returns: ``(K, M, n)`` returns, ``M`` samples of each of ``K`` states (``K, M >= 2``)
    :param q: ``(K, n)`` the critic's value of each state
    :return: ``(n,)`` arrays ``ceiling``, ``q_corr`` (corr(Q, G) over all ``K * M`` samples), ``q_mu_corr``
        (corr(Q, mu)), ``mu_std`` (``sqrt(B)``) and ``noise_std`` (``sqrt(W)``); nan where a variance is 0
    """
    k, m, _ = returns.shape
    if k < 2 or m < 2:
        raise ValueError(f"returns must hold >= 2 states of >= 2 samples each, got shape {returns.shape}")
    mean = returns.mean(axis=1)
    within = returns.var(axis=1, ddof=1).mean(axis=0)
    between = np.maximum(mean.var(axis=0, ddof=1) - within / m, 0.0)
    q_var = q.var(axis=0, ddof=1)
    cov = ((q - q.mean(axis=0)) * (mean - mean.mean(axis=0))).sum(axis=0) / (k - 1)
    samples, repeated = returns.reshape(k * m, -1), np.repeat(q, m, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return {
            "ceiling": np.sqrt(between / (between + within)),
            "q_corr": ((repeated - repeated.mean(0)) * (samples - samples.mean(0))).mean(0)
            / (repeated.std(0) * samples.std(0)),
            "q_mu_corr": cov / np.sqrt(q_var * between),
            "mu_std": np.sqrt(between),
            "noise_std": np.sqrt(within),
        }


def _join(states: Sequence[PolicyState]) -> PolicyState:
    """One ``predict`` state of several copies' states, in order (None for MASAC's stateless policy)."""
    if states[0] is None:
        return None
    return tuple(np.concatenate(parts) for parts in zip(*states, strict=True))  # type: ignore[arg-type]


def _part(state: PolicyState, index: int, n: int) -> PolicyState:
    return None if state is None else tuple(x[index * n : (index + 1) * n] for x in state)


def rebuild(env: MultiAgentVecEnv, seed: int, episode: Episode, t: int) -> None:
    """Put ``env`` at step ``t`` of ``episode`` (played from a reset with ``seed``) by replaying its actions."""
    assert episode.env_actions is not None, "the episode was not recorded by probe.play.play"
    obs = env.reset(seed=seed)
    for action in episode.env_actions[:t]:
        obs, _, _, _ = env.step(action)
    if not np.array_equal(np.asarray(obs), episode.obs[t]):
        raise RuntimeError(
            f"replaying the first {t} actions of a probe episode from its seed {seed} gave another observation: the "
            "task is not deterministic given its seed and actions, so its return ceiling cannot be measured. "
            "Pass --branch-states 0 to skip section 4 of the probe."
        )


def _continue(
    model: BaseAlgorithm, envs: Sequence[MultiAgentVecEnv], jobs: Sequence[tuple[int, Episode, int]], gamma: float
) -> tuple[np.ndarray, int]:
    """
    The return ``G_t`` after each job's ``(seed, episode, t)``: the trunk's ``a_t``, then the policy's own sampling.

    :return: ``(len(jobs), n)`` returns and the team steps taken (rebuilds included)
    """
    n = envs[0].n_agents
    returns = np.zeros((len(jobs), n))
    obs: list[np.ndarray] = []
    states: list[PolicyState] = []
    active: list[int] = []
    steps = 0
    for index, (seed, episode, t) in enumerate(jobs):
        rebuild(envs[index], seed, episode, t)
        observation, reward, dones, _ = envs[index].step(episode.env_actions[t])  # type: ignore[index]
        steps += t + 1
        returns[index] = reward
        obs.append(np.asarray(observation))
        states.append(episode.policy_states[t])  # type: ignore[index]
        if not dones[0]:
            active.append(index)
    discount = gamma
    while active and discount >= TAIL:
        batch = np.concatenate([obs[index] for index in active])
        actions, state = model.predict(  # type: ignore[arg-type]
            batch, state=_join([states[index] for index in active]), episode_start=np.zeros(len(batch), dtype=bool)
        )
        going_on = []
        for position, index in enumerate(active):
            observation, reward, dones, _ = envs[index].step(actions[position * n : (position + 1) * n])
            obs[index] = np.asarray(observation)
            returns[index] += discount * reward
            states[index] = _part(state, position, n)  # type: ignore[arg-type]
            if not dones[0]:
                going_on.append(index)
        steps += len(active)
        active, discount = going_on, discount * gamma
    return returns, steps


def return_ceiling(
    model: BaseAlgorithm,
    config: Mapping[str, Any],
    q_of: Callable[[Episode], np.ndarray],
    states: int = DEFAULT_STATES,
    continuations: int = DEFAULT_CONTINUATIONS,
    seed: int = 0,
) -> Branches:
    """
    Returns of ``states`` random states of the model's own episodes, ``continuations + 1`` samples each.

    :param model: A trained CLWPO or MASAC model (its stochastic ``predict`` continues the episodes)
    :param config: The run's ``config.yml`` (the task and its env settings)
    :param q_of: The first critic's ``Q(s_t, a_t)`` of the actions taken over one whole episode, ``(T, n)``
    :param states: Drawn states ``K``, uniformly over the steps of ``K / STATES_PER_EPISODE`` trunk episodes (more
        if those have fewer than ``K`` steps)
    :param continuations: Continuations per state besides the trunk's own return
    :param seed: Seed of the trunk episodes (``seed + TRUNK_SEED_OFFSET + j``) and of the draw
    """
    if states < 2 or continuations < 1:
        raise ValueError(
            f"the return ceiling needs --branch-states >= 2 and --continuations >= 1, got {states} and {continuations}; "
            "pass --branch-states 0 to skip it."
        )
    gamma: float = model.gamma  # type: ignore[attr-defined]
    envs = [probe_env(config, seed) for _ in range(min(CHUNK, states * continuations))]
    try:
        trunks: list[tuple[int, Episode]] = []
        # Several episodes, so that the drawn states are not the neighbours of one episode.
        while len(trunks) < -(-states // STATES_PER_EPISODE) or sum(len(ep.rewards) for _, ep in trunks) < states:
            trunk_seed = seed + TRUNK_SEED_OFFSET + len(trunks)
            envs[0].seed(trunk_seed)
            trunks.append((trunk_seed, play(model, envs[0], 1, 0, None)[0]))
        rows = [(j, t) for j, (_, ep) in enumerate(trunks) for t in range(len(ep.rewards))]
        drawn = sorted(np.random.default_rng(seed).choice(len(rows), size=states, replace=False))
        points = [rows[i] for i in drawn]
        jobs = [(trunks[j][0], trunks[j][1], t) for j, t in points for _ in range(continuations)]
        parts, steps = [], 0
        for start in range(0, len(jobs), CHUNK):
            returns, taken = _continue(model, envs, jobs[start : start + CHUNK], gamma)
            parts.append(returns)
            steps += taken
    finally:
        for env in envs:
            env.close()
    used = {j for j, _ in points}  # only the trunks with drawn states need Q and their own returns
    q = {j: q_of(trunks[j][1]) for j in used}
    own = {j: discounted_returns(trunks[j][1].rewards, gamma) for j in used}
    continued = np.concatenate(parts).reshape(states, continuations, -1)
    trunk_returns = np.stack([own[j][t] for j, t in points])[:, None]
    return Branches(
        np.concatenate([trunk_returns, continued], axis=1), np.stack([q[j][t] for j, t in points]), len(trunks), steps
    )
