"""
The algorithms the experiments CLI knows: one ``AlgoSpec`` per name in ``ALGOS``.

Adding an algorithm (MAPPO, MAMBA, ...) is one line in ``ALGOS`` plus its ``hyperparams/<name>.yml``.
Ablations are entries too: they reuse their base algorithm's hyperparameter file and pin the
constructor arguments that define them (``fixed``), so a run folder's ``config.yml`` shows them.

Classes are given as ``"module:Class"`` strings and imported on first use, so that ``--help``,
``table`` and ``plot`` do not import torch.
"""

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm


@dataclass(frozen=True)
class AlgoSpec:
    """
    How the CLI builds one algorithm.

    :param algo_class: ``"module:Class"`` of an SB3 ``BaseAlgorithm`` subclass
    :param label: Name shown in tables and plots
    :param hyperparams: Stem of the hyperparameter file in ``experiments/hyperparams/``
    :param fixed: Constructor arguments this entry pins (an ablation's switch); they override the
        file and cannot be overridden from the command line
    :param ablation_of: The registry name of the algorithm this entry ablates (drawn with it in Fig. 5)
    :param ablation_group: The Fig. 5 panel the ablation is drawn in (one of ``ABLATION_GROUPS``), beside its base
    :param parameter_sharing: A single-agent SB3 algorithm trained on SuperSuit's parameter-sharing
        pipeline (one policy over every agent) instead of a package algorithm on ``MultiAgentVecEnv``
    """

    algo_class: str
    label: str
    hyperparams: str
    fixed: Mapping[str, Any] = field(default_factory=dict)
    ablation_of: str | None = None
    ablation_group: str | None = None
    parameter_sharing: bool = False

    def __post_init__(self) -> None:
        if (self.ablation_of is None) != (self.ablation_group is None):
            raise ValueError("An ablation needs both ablation_of and ablation_group (its Fig. 5 panel).")
        if self.ablation_group is not None and self.ablation_group not in ABLATION_GROUPS:
            raise ValueError(f"ablation_group must be one of {ABLATION_GROUPS}, got {self.ablation_group!r}.")

    def load_class(self) -> "type[BaseAlgorithm]":
        """Import and return the algorithm class."""
        module_name, _, class_name = self.algo_class.partition(":")
        return getattr(importlib.import_module(module_name), class_name)

    def make_model(self, env: Any, algo_kwargs: Mapping[str, Any], seed: int, verbose: int = 0) -> "BaseAlgorithm":
        """
        Build the model on ``env``.

        :param env: The training env (a ``MultiAgentVecEnv``, or SuperSuit's vec env for parameter sharing)
        :param algo_kwargs: Constructor arguments, ``policy`` included (the ``fixed`` ones already merged)
        :param seed: Seed of the model's random generators
        :param verbose: SB3 verbosity
        """
        kwargs = dict(algo_kwargs)
        policy = kwargs.pop("policy", "CnnPolicy")
        return self.load_class()(policy, env, seed=seed, verbose=verbose, **kwargs)


# The panels of Fig. 5, in the paper's order (a)-(d).
ABLATION_GROUPS = ("sequence length", "rollout length", "policy learning", "representation")


def _clwpo_ablation(label: str, group: str, **fixed: Any) -> AlgoSpec:
    """A CLWPO ablation: CLWPO's hyperparameters with the switch ``fixed`` pinned."""
    return AlgoSpec("sb3_clwpo:CLWPO", label, "clwpo", fixed=fixed, ablation_of="clwpo", ablation_group=group)


ALGOS: dict[str, AlgoSpec] = {
    "clwpo": AlgoSpec("sb3_clwpo:CLWPO", "CLWPO", "clwpo"),
    "masac": AlgoSpec("sb3_clwpo:MASAC", "MASAC", "masac"),
    "mappo": AlgoSpec("sb3_clwpo:MAPPO", "MAPPO", "mappo"),
    "mamba": AlgoSpec("sb3_clwpo:MAMBA", "MAMBA", "mamba"),
    # The outside reference: what SB3 users run on PettingZoo (SuperSuit's pipeline, one shared policy).
    "ppo": AlgoSpec("stable_baselines3:PPO", "PPO (SB3, shared)", "ppo", parameter_sharing=True),
    # Fig. 5 ablations of CLWPO, one panel per group: (a) the window length T, (b) the initial rollout length k
    # (and the fixed rollout of Table 1), (c) how the policies learn, (d) the representation's objective.
    "clwpo_seq_len_8": _clwpo_ablation("CLWPO (seq_len 8)", "sequence length", seq_len=8),
    "clwpo_seq_len_32": _clwpo_ablation("CLWPO (seq_len 32)", "sequence length", seq_len=32),
    "clwpo_k_2": _clwpo_ablation("CLWPO (k = 2)", "rollout length", rollout_k=2),
    "clwpo_k_10": _clwpo_ablation("CLWPO (k = 10)", "rollout length", rollout_k=10),
    "clwpo_fixed_roll": _clwpo_ablation("CLWPO (fixed rollout)", "rollout length", rollout_length="fixed"),
    "clwpo_image": _clwpo_ablation("CLWPO (imagination only)", "policy learning", model_free_weight=0.0),
    "clwpo_masac": _clwpo_ablation("CLWPO (MASAC only)", "policy learning", imagination=False),
    "clwpo_rec_obs": _clwpo_ablation("CLWPO (reconstruct obs.)", "representation", contrastive=False),
}


def get_spec(algo: str) -> AlgoSpec:
    """The registry entry of ``algo``, with the known names in the error."""
    try:
        return ALGOS[algo]
    except KeyError:
        raise ValueError(f"Unknown algorithm {algo!r}. Registered: {', '.join(ALGOS)}.") from None


def label(algo: str) -> str:
    """Display name of ``algo``; upper case for algorithms that are not registered (the paper's MAPPO, MAMBA)."""
    spec = ALGOS.get(algo)
    return spec.label if spec is not None else algo.upper()


def algo_sort_key(algo: str) -> tuple[int, str]:
    """Registry order first, then unregistered algorithms by name."""
    names = list(ALGOS)
    return (names.index(algo) if algo in names else len(names), algo)
