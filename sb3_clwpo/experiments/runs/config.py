"""
Hyperparameters of a run: ``hyperparams/<algo>.yml``, command-line overrides, and where each key goes.

A hyperparameter file has a ``default`` entry and one entry per task (as in the RL Baselines3 Zoo);
a task's entry is merged over the default (nested mappings key by key). Inside an entry, the ``env``
mapping goes to the env builder (``n_envs``, ``frame_stack``, ``image_size``, and PettingZoo kwargs
such as ``max_cycles``), the ``eval`` mapping to the evaluation callback (``eval_freq``,
``n_eval_episodes``), and every other key to the algorithm's constructor (``policy`` included).

Overrides are ``key:value`` strings whose value is read with ``yaml.safe_load``
(``learning_starts:2000``, ``policy_kwargs:"{features_dim: 64}"``). A key goes to ``env`` or ``eval``
when it is written ``env.key`` / ``eval.key``, when the entry's section already has it, or when it is
one of the env builder's / evaluation's own arguments; otherwise it goes to the algorithm.
"""

import copy
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from sb3_clwpo.experiments.runs.registry import get_spec

# The YAMLs are package data of ``sb3_clwpo.experiments``, one folder above this sub-package.
HYPERPARAMS_DIR = Path(__file__).parents[1] / "hyperparams"
ENV_SECTION, EVAL_SECTION = "env", "eval"
# Arguments of the env builders (and ``max_cycles``, which every task takes) and of the evaluation: they
# route to their section even when the hyperparameter file does not list them (``n_envs:1`` must not
# become an algorithm argument).
ENV_KEYS = frozenset({"n_envs", "image_size", "grayscale", "frame_stack", "num_cpus", "continuous", "max_cycles"})
EVAL_KEYS = frozenset({"eval_freq", "n_eval_episodes", "deterministic"})
DEFAULT_EVAL = {"eval_freq": 2_000, "n_eval_episodes": 4}

# PyYAML follows YAML 1.1, where ``1e-3`` (no dot) is a string; on the command line it means a float.
_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``update`` over ``base``; nested mappings are merged key by key, everything else is replaced."""
    merged = copy.deepcopy(dict(base))
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def read_hyperparams(name: str, task: str, folder: Path = HYPERPARAMS_DIR) -> dict[str, Any]:
    """
    The ``default`` entry of ``<folder>/<name>.yml`` with the ``task`` entry merged over it.

    :param name: Stem of the hyperparameter file
    :param task: Task name; a task without its own entry uses the default alone
    :param folder: Folder of the hyperparameter files
    """
    path = folder / f"{name}.yml"
    with open(path) as file:
        entries = yaml.safe_load(file) or {}
    if "default" not in entries and task not in entries:
        raise ValueError(f"{path} has neither a 'default' entry nor one for task {task!r}.")
    hyperparams = deep_merge(entries.get("default") or {}, entries.get(task) or {})
    hyperparams.setdefault(ENV_SECTION, {})
    hyperparams[EVAL_SECTION] = {**DEFAULT_EVAL, **(hyperparams.get(EVAL_SECTION) or {})}
    return hyperparams


def parse_value(text: str) -> Any:
    """A command-line value: YAML, with ``1e-3``-style numbers read as floats."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as error:
        # Shells eat quotes and brackets; say which value it was and how to quote it.
        problem = getattr(error, "problem", None) or error
        hint = "quote it for the shell, e.g. 'train_freq:[4, step]'"
        raise ValueError(f"value {text!r} is not YAML ({problem}); {hint}.") from None
    if isinstance(value, str) and _FLOAT.match(value):
        return float(value)
    return value


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``["key:value", ...]`` -> ``{key: value}`` (values parsed with ``parse_value``)."""
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition(":")
        if not sep or not key:
            raise ValueError(f"Hyperparameter override {item!r} is not of the form key:value.")
        overrides[key.strip()] = parse_value(text)
    return overrides


def apply_overrides(hyperparams: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Set each override in the section it belongs to (see the module docstring)."""
    result = deep_merge(hyperparams, {})
    for key, value in overrides.items():
        section, dot, name = key.partition(".")
        if dot and section in (ENV_SECTION, EVAL_SECTION):
            result.setdefault(section, {})[name] = value
        elif key in ENV_KEYS or key in result.get(ENV_SECTION, {}):
            result.setdefault(ENV_SECTION, {})[key] = value
        elif key in EVAL_KEYS or key in result.get(EVAL_SECTION, {}):
            result.setdefault(EVAL_SECTION, {})[key] = value
        else:
            result[key] = value
    return result


def resolve_hyperparams(algo: str, task: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """
    The final hyperparameters of a run of ``algo`` on ``task``: file, then overrides, then the entry's ``fixed``.

    :raises ValueError: An override of a key the registry entry pins (it would undo an ablation)
    """
    spec = get_spec(algo)
    overrides = dict(overrides or {})
    pinned = sorted(set(overrides) & set(spec.fixed))
    if pinned:
        raise ValueError(f"{algo} pins {pinned} (it is defined by {dict(spec.fixed)}); use its base algorithm to vary them.")
    hyperparams = apply_overrides(read_hyperparams(spec.hyperparams, task), overrides)
    hyperparams.update(copy.deepcopy(dict(spec.fixed)))
    return hyperparams


def split_hyperparams(hyperparams: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``(env_kwargs, eval_kwargs, algo_kwargs)`` of resolved hyperparameters, ready to pass on."""
    env_kwargs = dict(hyperparams.get(ENV_SECTION) or {})
    eval_kwargs = dict(hyperparams.get(EVAL_SECTION) or {})
    algo_kwargs = {key: value for key, value in hyperparams.items() if key not in (ENV_SECTION, EVAL_SECTION)}
    # YAML has no tuples, and SB3 only recognises ``train_freq=(n, "episode")`` as a tuple.
    if isinstance(algo_kwargs.get("train_freq"), list):
        algo_kwargs["train_freq"] = tuple(algo_kwargs["train_freq"])
    return env_kwargs, eval_kwargs, algo_kwargs
