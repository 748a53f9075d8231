"""The printed report of ``experiments probe`` (``format_report``) and where its files go."""

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

TEST_FRACTION = 0.3  # section 3's read-outs are scored on the last 30% of the episodes
SOURCES = {"encoder": "encoder output", "actor_input": "actor input", "critic_input": "critics' input"}


def _num(value: float | None) -> str:
    return "nan" if value is None or not np.isfinite(value) else f"{value:.3f}"


def _interval(bounds: Sequence[float | None]) -> str:
    return f"[{_num(bounds[0])}, {_num(bounds[1])}]"


def format_report(report: Mapping[str, Any]) -> str:
    """The printed report of ``probe``'s numbers."""
    alpha = np.array(report["alpha"])
    lines = [
        f"probe of {report['run_folder']} (model {report['model']})",
        f"{report['model_class']} (algo {report['algo']}) on {report['task']}, run seed {report['seed']}; "
        f"probe seed {report['probe_seed']}, the model's stochastic policy",
        f"played {report['episodes_played']} episodes, {report['steps_played']} steps "
        f"({report['terminated_episodes']} ended by the game, the others by the time limit)",
        "",
        f"1. Q-return correlation (first critic, actions taken; first {report['q_return_episodes']} episodes, "
        f"{report['q_return_rows']} agent-steps)",
        f"   gamma {report['gamma']:.3f}; temperatures alpha mean {_num(alpha.mean())} "
        f"(min {_num(alpha.min())}, max {_num(alpha.max())})",
        f"   corr(Q, G) {_num(report['q_return_corr'])} | mean Q {_num(report['mean_q'])} | "
        f"mean G {_num(report['mean_return'])} | action gap (max_a Q - min_a Q) {_num(report['action_gap'])}",
        "   (G sums rewards only: the soft Q also counts entropy bonuses; time-limit ends are not bootstrapped)",
        f"   corr(Q, G_soft) {_num(report['q_soft_return_corr'])} | mean G_soft {_num(report['mean_soft_return'])} "
        "(G_soft adds gamma alpha_i H_i(s') at each step, what the soft Q estimates)",
        *(
            f"   {agent}: corr(Q, G) {_num(report['q_return_corr_by_agent'][agent])} "
            f"{_interval(report['q_return_corr_interval_by_agent'][agent])} | "
            f"corr(Q, G_soft) {_num(report['q_soft_return_corr_by_agent'][agent])} "
            f"{_interval(report['q_soft_return_corr_interval_by_agent'][agent])}"
            for agent in report["agents"]
        ),
        "   (per agent: each agent's own entropy bonus shifts its soft Q, which the pooled correlations mix;",
        "   [90% interval from resampling whole episodes])",
        "",
        "2. Between-state spread of the inputs (std over states per dimension, averaged over dimensions and agents)",
        "   input             | dims | std   | mean |value|",
    ]
    for name, key in (("actor (per agent)", "actor_input"), ("critics (joint)", "critic_input")):
        lines.append(
            f"   {name:17s} | {report[key + '_dim']:4d} | {_num(report[key + '_std'])} | {_num(report[key + '_mean_abs'])}"
        )
    return "\n".join([*lines, "", *_r2_lines(report), "", *_ceiling_lines(report)])


def _r2_lines(report: Mapping[str, Any]) -> list[str]:
    """Section 3 of the report."""
    if report["r2"] is None:
        return [f"3. Ridge R^2 of the decision variables: skipped, {report['r2_note']}."]
    labels = report["r2_variables"]
    lines = [
        f"3. Ridge R^2 on the last {TEST_FRACTION:.0%} of episodes ({report['r2_train_rows']} train rows, "
        f"{report['r2_test_rows']} test rows; 1: linear read-out, 0: no better than the mean)"
    ]
    width = max(5, *(len(agent) for agent in report["r2"]))
    header = " | ".join(f"{label:>6s}" for label in labels.values())
    lines.append(f"   {'agent':{width}s} | {'input':14s} | dims | {header}")
    for agent, by_source in report["r2"].items():
        for source, scores in by_source.items():
            row = " | ".join(f"{_num(scores[key]):>{max(6, len(label))}s}" for key, label in labels.items())
            lines.append(f"   {agent:{width}s} | {SOURCES[source]:14s} | {report[source + '_dim']:4d} | {row}")
    return lines


def _ceiling_lines(report: Mapping[str, Any]) -> list[str]:
    """Section 4 of the report."""
    ceiling = report["return_ceiling"]
    if ceiling is None:
        return ["4. Return ceiling: skipped (--branch-states 0)."]
    width = max(5, *(len(agent) for agent in ceiling["by_agent"]))
    lines = [
        f"4. Return ceiling: {ceiling['returns_per_state']} returns of each of {ceiling['states']} random states of "
        f"{ceiling['trunk_episodes']} episodes (the episode's own and {ceiling['returns_per_state'] - 1} "
        f"continuations of the policy after the same a_t; {ceiling['env_steps']} team steps)",
        f"   {'agent':{width}s} | ceiling | corr(Q, G) | corr(Q, E[G]) | std of E[G] | std of G - E[G]",
    ]
    for agent, stats in ceiling["by_agent"].items():
        lines.append(
            f"   {agent:{width}s} | {_num(stats['ceiling']):>7s} | {_num(stats['q_corr']):>10s} | "
            f"{_num(stats['q_mu_corr']):>13s} | {_num(stats['mu_std']):>11s} | {_num(stats['noise_std']):>15s}"
        )
    lines += [
        "   (ceiling: the highest corr(Q, G) any critic can reach against single returns, sqrt(Var E[G] / Var G);",
        "   corr(Q, E[G]): the critic against what it estimates, the returns' sampling noise taken out)",
    ]
    return lines


def jsonable(value: Any) -> Any:
    """Non-finite floats as None (strict JSON)."""
    if isinstance(value, dict):
        return {key: jsonable(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(item) for item in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def report_path(path: str | Path | None, name: str) -> Path | None:
    """``path`` itself, or ``path / name`` when ``path`` is a folder (an existing one, or a path ending in /)."""
    if path is None:
        return None
    folder = Path(path).is_dir() or str(path).endswith(("/", os.sep))
    return Path(path) / name if folder else Path(path)
