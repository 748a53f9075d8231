"""
``probe``: diagnostics of a trained CLWPO or MASAC run folder (``<log-folder>/<algo>/<task>/seed_<n>/``).

It plays episodes with the model's own stochastic policy (as in training) on one env copy built with the
run's env settings (``config.yml``), runs the model's networks over each whole episode and reports:

1. Q-return correlation: the first critic's ``Q(s_t, a_t)`` of the actions taken, for every agent and step of
   the first ``episodes`` episodes, against the discounted return that followed,
   ``G_t = sum_k gamma^k r_{t+1+k}`` (rewards only: the soft Q also counts entropy bonuses, and time-limit
   ends are not bootstrapped), as ``corr(Q, G)`` over all agents and rows, with the means of both, and for
   discrete actions the action gap ``max_a Q - min_a Q`` of each agent's own actions (the first critic's),
   averaged over those rows: whether the critics rank actions at all. Beside it ``corr(Q, G_soft)`` against what
   the soft Q estimates (Eq. 3-4): ``G_soft_t = r_{t+1} + gamma (alpha_i H_i(s_{t+1}) + G_soft_{t+1})`` with agent
   ``i``'s temperature and its policy's entropy at each next state (exact for discrete actions, the sampled
   ``-log pi`` for continuous ones): a low ``corr(Q, G)`` with a high ``corr(Q, G_soft)`` is a critic that tracks
   entropy bonuses more than rewards. Both also per agent (``corr(Q_i, G_i)`` over agent ``i``'s rows): each agent's
   soft Q carries its own entropy bonus ``alpha_i H_i / (1 - gamma)``, so with temperatures far apart the pooled
   correlation mostly measures the offset between agents, not how well any critic tracks its returns;
2. between-state spread of the actor's input and of the critics' input: the std over states of each
   dimension, averaged over dimensions (and agents), with the mean ``|value|`` per dimension for scale;
3. ridge R^2 of the task's decision variables (``state``) from the encoder output, the actor's input
   and the critics' input of each agent: standardised inputs, ridge strength picked on the last fifth of the
   first 70% of episodes, R^2 on the last 30% (1: a linear read-out recovers it; 0: no better than the mean).
   Tasks without a state reader (``pursuit``) skip it with a note.
4. the return ceiling (``return_ceiling``): how high ``corr(Q, G)`` can go at all, since one realised return is a
   noisy sample of what a critic estimates, and the critic's correlation with that estimate ``E[G | history, a]``
   itself, from the returns of random states of the policy's episodes, each replayed and continued several times
   (``--branch-states 0`` skips it).

The inputs: CLWPO's encoder output is ``Posterior.embed``; its actor reads agent ``i``'s features
``f^i_t = [h^i_t, s^i_t, e^i_t]`` (GRU state, local-latent mean and encoder output) and its critics every
agent's features side by side.
MASAC's actor reads its encoder features and its critics those of every agent side by side.

Usage::

    python -m sb3_clwpo.experiments probe logs/cpu/clwpo/cooperative_pong/seed_0 --out probe.txt --json probe.json
"""

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_clwpo.common.soft_actor_critic import action_gaps
from sb3_clwpo.experiments.probe.play import Episode, discounted_returns, play, probe_env
from sb3_clwpo.experiments.probe.report import SOURCES, TEST_FRACTION, format_report, jsonable, report_path
from sb3_clwpo.experiments.probe.return_ceiling import (
    DEFAULT_CONTINUATIONS,
    DEFAULT_STATES,
    Branches,
    ceiling_stats,
    return_ceiling,
)
from sb3_clwpo.experiments.probe.state import StateReader, ridge_r2, state_reader
from sb3_clwpo.experiments.runs import folders
from sb3_clwpo.experiments.runs.registry import ALGOS

SUPPORTED_CLASSES = ("sb3_clwpo:CLWPO", "sb3_clwpo:MASAC")
INTERVAL, INTERVAL_DRAWS = 0.9, 2_000  # section 1's per-agent intervals: 90%, from 2000 episode resamples
DEFAULT_EPISODES, DEFAULT_STEPS, DEFAULT_SEED = 20, 5_000, 123


class Inputs(NamedTuple):
    """What the networks read over one episode, and the first critic's value of the actions taken."""

    encoder: np.ndarray  # (T, n, E)
    actor_input: np.ndarray  # (T, n, F)
    critic_input: np.ndarray  # (T, n * F)
    q: np.ndarray  # (T, n)
    gap: np.ndarray  # (T, n) max_a Q - min_a Q of the own actions; nan for continuous actions
    entropy: np.ndarray  # (T, n) the actor's entropy at each state (a sampled -log pi for continuous actions)


def algos_of(classes: Sequence[str]) -> list[str]:
    """Registry names whose algorithm class is one of ``classes``."""
    return [name for name, spec in ALGOS.items() if spec.algo_class in classes]


def supported_algos() -> list[str]:
    """Registry names whose models ``probe`` reads (CLWPO, its ablations and MASAC)."""
    return algos_of(SUPPORTED_CLASSES)


def _train_hint(path: Path) -> str:
    """The ``experiments train`` command that writes ``path`` (its ``command.txt`` when there is one)."""
    if (path / folders.COMMAND).is_file():
        return (path / folders.COMMAND).read_text().strip()
    command = "python -m sb3_clwpo.experiments train"
    if path.name.startswith("seed_") and path.name[5:].isdigit() and len(path.parts) >= 3:
        algo, task, log_folder = path.parent.parent.name, path.parent.name, path.parent.parent.parent
        return f"{command} --algo {algo} --task {task} --seed {path.name[5:]} --log-folder {log_folder}"
    return f"{command} --algo ALGO --task TASK --seed SEED --log-folder LOG_FOLDER"


def load_finished_run(
    run_folder: str | Path, command: str, classes: Sequence[str], names: str, device: str = "cpu"
) -> tuple[dict[str, Any], BaseAlgorithm]:
    """
    ``config.yml`` and the final model of a finished run folder whose algorithm class is one of ``classes``.

    :param run_folder: ``<log-folder>/<algo>/<task>/seed_<n>/`` of a finished run
    :param command: The subcommand asking (its name goes into the error messages)
    :param classes: The ``"module:Class"`` names the command reads
    :param names: How the error messages name them, e.g. ``"CLWPO and MASAC"``
    :param device: Torch device of the model
    :raises FileNotFoundError: The folder lacks ``config.yml`` or ``model.zip`` (the message says how to train it)
    :raises ValueError: The run's algorithm is not one of ``classes``, or its config names no task
    """
    path = Path(run_folder)
    missing = [name for name in (folders.CONFIG, folders.MODEL) if not (path / name).is_file()]
    if missing:
        lacks, hint = f"RUN_FOLDER {path} has no {' or '.join(missing)}", _train_hint(path)
        if (path / folders.DONE).is_file():
            # The repository's result folders are finished runs without their models (too large to commit); train
            # would skip a finished run.
            raise FileNotFoundError(
                f"{lacks}: it is a finished run without its model. Train it again with `{hint} --overwrite` (or into "
                f"another --log-folder), then run `{command}` on that run folder."
            )
        raise FileNotFoundError(
            f"{lacks}: it is not a finished run. Train it first with `{hint}`, then run `{command}` on that run folder."
        )
    config = yaml.safe_load((path / folders.CONFIG).read_text()) or {}
    algo = config.get("algo")
    spec = ALGOS.get(str(algo))
    if spec is None or spec.algo_class not in classes:
        kind = f" ({spec.algo_class})" if spec is not None else " (not a registered algorithm)"
        raise ValueError(
            f"RUN_FOLDER {path} is a {algo!r}{kind} run; {command} supports {names} runs only "
            f"(algos {', '.join(algos_of(classes))}). Pass the run folder of one of those instead."
        )
    if "task" not in config:
        raise ValueError(f"{path / folders.CONFIG} names no task; pass a run folder written by `experiments train`.")
    model = spec.load_class().load(str(path / folders.MODEL), device=device)
    model.policy.set_training_mode(False)
    return config, model


def load_run(run_folder: str | Path, device: str = "cpu") -> tuple[dict[str, Any], BaseAlgorithm]:
    """``config.yml`` and the final model of a finished CLWPO or MASAC run folder (``load_finished_run``)."""
    return load_finished_run(run_folder, "probe", SUPPORTED_CLASSES, "CLWPO and MASAC", device)


def _taken_q(model: BaseAlgorithm, state: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """
    The first critic's ``Q(s_t, a_t)`` of the actions taken and its action gap: ``(T, D), (T, n[, A]) -> 2 x (T, n)``.

    The gap (``max_a Q - min_a Q`` over each agent's own actions) is nan for continuous actions.
    """
    policy: Any = model.policy
    encoded = policy.head.encode(actions)
    if isinstance(model.action_space, spaces.Box):
        q_taken = policy.q_values(state, encoded, own_actions=encoded)[0].squeeze(-1)
        return q_taken, th.full_like(q_taken, float("nan"))
    q = policy.q_values(state, encoded)[0]  # (T, n, n_actions)
    return q.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1), action_gaps(q)


@th.no_grad()
def clwpo_inputs(model: BaseAlgorithm, episode: Episode) -> Inputs:
    """CLWPO's representation pass over one whole episode (``a_{t-1}`` zero at its start), as in training."""
    policy: Any = model.policy
    actions = th.as_tensor(episode.actions, device=policy.device)
    encoded = policy.head.encode(actions)
    prev = th.zeros_like(encoded)
    prev[1:] = encoded[:-1]
    is_first = th.zeros(1, len(actions), device=policy.device)
    is_first[:, 0] = 1.0
    obs = th.as_tensor(episode.obs, device=policy.device).unsqueeze(0)
    with policy.autocast():
        posterior = policy.representation.observe(obs, prev.unsqueeze(0), is_first)
    features = policy.representation.features(posterior.hidden, posterior.local_mean, posterior.embed)[0]  # (T, n, F)
    critic = features.flatten(-2)
    q, gap = _taken_q(model, critic, actions)
    arrays = (posterior.embed[0], features, critic, q, gap, _entropy(model, features))
    return Inputs(*(x.float().cpu().numpy().astype(np.float64) for x in arrays))


@th.no_grad()
def masac_inputs(model: BaseAlgorithm, episode: Episode, chunk: int = 512) -> Inputs:
    """MASAC's encoder features (its actors' input) over one episode, in chunks, and its critics' joint state."""
    policy: Any = model.policy
    obs = th.as_tensor(episode.obs, device=policy.device)
    features = th.cat([policy.encode(part) for part in obs.split(chunk)])  # (T, n, F)
    critic = features.flatten(-2)
    q, gap = _taken_q(model, critic, th.as_tensor(episode.actions, device=policy.device))
    arrays = [x.float().cpu().numpy().astype(np.float64) for x in (features, critic, q, gap, _entropy(model, features))]
    return Inputs(arrays[0], *arrays)


def _entropy(model: BaseAlgorithm, features: th.Tensor) -> th.Tensor:
    """Each agent's policy entropy at each state, ``(T, n, F) -> (T, n)``: exact (discrete) or a sampled ``-log pi``."""
    return model.policy.act(features).entropy()  # type: ignore[operator]


def soft_returns(rewards: np.ndarray, entropy: np.ndarray, alpha: np.ndarray, gamma: float) -> np.ndarray:
    """
    What a soft Q estimates (Eq. 3-4): ``G_t = r_{t+1} + gamma (alpha H(s_{t+1}) + G_{t+1})`` over one episode, ``(T, n)``.

    :param rewards: ``(T, n)`` the reward after each row's action
    :param entropy: ``(T, n)`` each agent's policy entropy at each row's state (row ``t + 1`` is ``s_{t+1}``)
    :param alpha: ``(n,)`` the temperatures
    :param gamma: Discount factor
    """
    bonus = np.zeros_like(rewards)
    bonus[:-1] = alpha * entropy[1:]  # no next state after the last row
    return discounted_returns(rewards + gamma * bonus, gamma)


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of the flattened arrays; nan when either is constant."""
    a, b = a.ravel(), b.ravel()
    if len(a) < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def agent_correlations(a: np.ndarray, b: np.ndarray, agents: Sequence[str]) -> dict[str, float]:
    """``{agent: corr(a[:, i], b[:, i])}`` of ``(rows, n)`` arrays: one Pearson correlation per agent's column."""
    return {agent: correlation(a[:, i], b[:, i]) for i, agent in enumerate(agents)}


def episode_intervals(a: Sequence[np.ndarray], b: Sequence[np.ndarray], seed: int, draws: int = INTERVAL_DRAWS) -> np.ndarray:
    """
    ``INTERVAL`` bootstrap intervals of each agent's ``corr(a, b)`` over episodes, ``(n, 2)`` (nan if undefined).

    The rows of one episode are far from independent (a state and its successor have nearly the same Q and G), so
    the interval resamples whole episodes with replacement; each draw's correlation is computed exactly from the
    episodes' sums (count, a, b, a^2, b^2, ab per agent).

    :param a: Per episode ``(T_e, n)``, e.g. Q
    :param b: Per episode ``(T_e, n)``, e.g. the realised returns
    :param seed: Seed of the resampling
    :param draws: Bootstrap draws
    """
    sums = np.stack(
        [
            np.stack([np.full(x.shape[1], len(x)), x.sum(0), y.sum(0), (x * x).sum(0), (y * y).sum(0), (x * y).sum(0)])
            for x, y in zip(a, b, strict=True)
        ]
    )  # (E, 6, n)
    counts = np.random.default_rng(seed).multinomial(len(a), np.full(len(a), 1.0 / len(a)), size=draws)  # (draws, E)
    m, sa, sb, saa, sbb, sab = np.einsum("de,ekn->kdn", counts, sums)
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = (sab / m - sa * sb / m**2) / np.sqrt((saa / m - (sa / m) ** 2) * (sbb / m - (sb / m) ** 2))
    corr[~np.isfinite(corr)] = np.nan
    bounds = np.full((corr.shape[1], 2), np.nan)
    defined = ~np.isnan(corr).all(axis=0)  # an agent whose every draw is undefined keeps nan, the others their bounds
    if defined.any():
        bounds[defined] = np.nanquantile(corr[:, defined], [(1.0 - INTERVAL) / 2, (1.0 + INTERVAL) / 2], axis=0).T
    return bounds


def _spread(name: str, x: np.ndarray) -> dict[str, float]:
    """Std over rows (axis 0) per dimension and mean ``|value|`` per dimension, both averaged over the rest."""
    return {f"{name}_std": float(x.std(0).mean()), f"{name}_mean_abs": float(np.abs(x).mean())}


def _read_outs(
    inputs: list[Inputs], played: list[Episode], reader: StateReader, agents: tuple[str, ...]
) -> tuple[dict[str, Any], int, int]:
    """Section 3: ``{agent: {source: {variable: R^2}}}`` and the train and test row counts."""
    episode = np.concatenate([np.full(len(ep.rewards), index) for index, ep in enumerate(played)])
    cut = np.quantile(np.arange(len(played)), 1.0 - TEST_FRACTION)
    train, test = np.flatnonzero(episode <= cut), np.flatnonzero(episode > cut)
    state = np.concatenate([ep.state for ep in played if ep.state is not None])  # (rows, n, V)
    variables = range(state.shape[-1])
    r2: dict[str, Any] = {agent: {source: {} for source in SOURCES} for agent in agents}
    features = {source: np.concatenate([getattr(x, source) for x in inputs]) for source in SOURCES}
    # The critics' input is one joint state for every agent: one fit serves every agent's targets.
    joint = ridge_r2(features["critic_input"], [state[:, i, v] for i in range(len(agents)) for v in variables], train, test)
    for i, agent in enumerate(agents):
        for source in ("encoder", "actor_input"):
            scores = ridge_r2(features[source][:, i], [state[:, i, v] for v in variables], train, test)
            r2[agent][source] = dict(zip(reader.variables, scores, strict=True))
        r2[agent]["critic_input"] = dict(
            zip(reader.variables, joint[i * len(variables) : (i + 1) * len(variables)], strict=True)
        )
    return r2, len(train), len(test)


def probe(
    run_folder: str | Path,
    episodes: int = DEFAULT_EPISODES,
    steps: int = DEFAULT_STEPS,
    seed: int = DEFAULT_SEED,
    device: str = "cpu",
    branch_states: int = DEFAULT_STATES,
    continuations: int = DEFAULT_CONTINUATIONS,
) -> dict[str, Any]:
    """
    The numbers of the report (see the module docstring) of one run folder.

    :param run_folder: A finished run folder of a CLWPO or MASAC run
    :param episodes: Episodes of section 1 (at least this many are played)
    :param steps: Team steps for sections 2 and 3 (whole episodes are played until there are this many)
    :param seed: Seed of the probe's env and of the policy's action sampling
    :param device: Torch device of the model
    :param branch_states: States whose returns section 4 samples (``return_ceiling``); 0 skips section 4
    :param continuations: Continuations of the policy from each of those states, besides the trunk's own return
    :return: A JSON-ready mapping (``q_return_corr``, ``actor_input_std``, ``critic_input_std``, ``r2``,
        ``return_ceiling`` ...)
    """
    if episodes < 1:
        raise ValueError(f"episodes (--episodes) must be >= 1, got {episodes}; pass a positive number of episodes.")
    if steps < 0:
        raise ValueError(f"steps (--steps) must be >= 0, got {steps}; pass 0 to play --episodes episodes only.")
    if branch_states != 0 and (branch_states < 2 or continuations < 1):
        raise ValueError(
            f"branch_states (--branch-states) must be 0 or >= 2 and continuations (--continuations) >= 1, got "
            f"{branch_states} and {continuations}; pass --branch-states 0 to skip the return ceiling."
        )
    config, model = load_run(run_folder, device)
    print(f"probe: playing {run_folder} for at least {episodes} episodes and {steps} steps ...", file=sys.stderr)
    task = config["task"]
    reader = state_reader(task)
    agents = tuple(model.env_layout.agent_ids)  # type: ignore[attr-defined]
    th.manual_seed(seed)
    env = probe_env(config, seed)
    try:
        played = play(model, env, episodes, steps, reader)
    finally:
        env.close()
    inputs_of = clwpo_inputs if hasattr(model.policy, "representation") else masac_inputs
    inputs = [inputs_of(model, ep) for ep in played]

    q_parts = [x.q for x in inputs[:episodes]]
    gamma: float = model.gamma  # type: ignore[attr-defined]
    alpha = model.log_ent_coef.detach().exp().cpu().numpy().astype(np.float64)  # type: ignore[attr-defined]
    g_parts = [discounted_returns(ep.rewards, gamma) for ep in played[:episodes]]
    g_soft_parts = [
        soft_returns(ep.rewards, x.entropy, alpha, gamma) for ep, x in zip(played[:episodes], inputs[:episodes], strict=True)
    ]
    q, g, g_soft = (np.concatenate(parts) for parts in (q_parts, g_parts, g_soft_parts))
    actor = np.concatenate([x.actor_input for x in inputs])
    critic = np.concatenate([x.critic_input for x in inputs])
    report: dict[str, Any] = {
        "run_folder": str(run_folder),
        "model": str(Path(run_folder) / folders.MODEL),
        "algo": config["algo"],
        "model_class": type(model).__name__,
        "task": task,
        "seed": config.get("seed"),
        "probe_seed": seed,
        "agents": list(agents),
        "gamma": float(gamma),
        "alpha": [float(a) for a in alpha],
        "episodes_played": len(played),
        "steps_played": int(sum(len(ep.rewards) for ep in played)),
        "terminated_episodes": int(sum(ep.terminated for ep in played)),
        "q_return_episodes": min(episodes, len(played)),
        "q_return_rows": int(q.size),
        "q_return_corr": correlation(q, g),
        "q_soft_return_corr": correlation(q, g_soft),
        "q_return_corr_by_agent": agent_correlations(q, g, agents),
        "q_soft_return_corr_by_agent": agent_correlations(q, g_soft, agents),
        "q_return_corr_interval_by_agent": dict(zip(agents, episode_intervals(q_parts, g_parts, seed).tolist(), strict=True)),
        "q_soft_return_corr_interval_by_agent": dict(
            zip(agents, episode_intervals(q_parts, g_soft_parts, seed).tolist(), strict=True)
        ),
        "mean_soft_return": float(g_soft.mean()),
        "mean_q": float(q.mean()),
        "action_gap": float(np.concatenate([x.gap for x in inputs[:episodes]]).mean()),
        "mean_return": float(g.mean()),
        "encoder_dim": int(inputs[0].encoder.shape[-1]),
        "actor_input_dim": int(actor.shape[-1]),
        "critic_input_dim": int(critic.shape[-1]),
        **_spread("actor_input", actor),
        **_spread("critic_input", critic),
        **dict.fromkeys(("r2", "r2_variables", "r2_note", "r2_train_rows", "r2_test_rows", "return_ceiling")),
    }
    if branch_states:
        report["return_ceiling"] = _ceiling_report(
            return_ceiling(model, config, lambda ep: inputs_of(model, ep).q, branch_states, continuations, seed), agents
        )
    if reader is None:
        report["r2_note"] = f"task {task!r} has no game-state reader (readers: cooperative_pong and the pistonball tasks)"
    elif len(played) < 2:
        report["r2_note"] = "fewer than 2 episodes were played; raise --steps or --episodes to split train and test episodes"
    else:
        report["r2"], report["r2_train_rows"], report["r2_test_rows"] = _read_outs(inputs, played, reader, agents)
        report["r2_variables"] = dict(zip(reader.variables, reader.labels, strict=True))
    return report


def _ceiling_report(branches: Branches, agents: Sequence[str]) -> dict[str, Any]:
    """Section 4's numbers: ``ceiling_stats`` per agent, with what was sampled."""
    stats = ceiling_stats(branches.returns, branches.q)
    return {
        "states": int(branches.returns.shape[0]),
        "returns_per_state": int(branches.returns.shape[1]),
        "trunk_episodes": branches.trunk_episodes,
        "env_steps": branches.env_steps,
        "by_agent": {agent: {key: float(values[i]) for key, values in stats.items()} for i, agent in enumerate(agents)},
    }


def run_probe(
    run_folder: str | Path,
    episodes: int = DEFAULT_EPISODES,
    steps: int = DEFAULT_STEPS,
    seed: int = DEFAULT_SEED,
    device: str = "cpu",
    out: str | Path | None = None,
    json_path: str | Path | None = None,
    branch_states: int = DEFAULT_STATES,
    continuations: int = DEFAULT_CONTINUATIONS,
) -> str:
    """
    ``probe`` and ``format_report``; writes the text to ``out`` and the numbers to ``json_path`` when given (a folder
    gets ``probe.txt`` / ``probe.json``; both are resolved before the minutes of play, not after).
    """
    out, json_path = report_path(out, "probe.txt"), report_path(json_path, "probe.json")
    report = probe(run_folder, episodes, steps, seed, device, branch_states, continuations)
    text = format_report(report)
    for path, content in ((out, text + "\n"), (json_path, json.dumps(jsonable(report), indent=2) + "\n")):
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(content)
    return text
