"""
``MultiAgentAlgorithmMixin``: what every algorithm on a ``MultiAgentVecEnv`` shares, whatever its SB3 base class.

MASAC and CLWPO (through ``MultiAgentOffPolicyAlgorithm``) and MAPPO (an ``OnPolicyAlgorithm``) put it first in
their bases, so that its methods wrap SB3's:

- the env layout (task, agents, spaces) is saved with the model and checked on ``load`` / ``set_env``;
- episode statistics are the team records, one per finished copy, not one per agent;
- a ``KeyboardInterrupt`` inside ``learn`` closes the callbacks (progress bar) and leaves a model that saves;
- a NaN or inf loss fails loudly, naming the loss and what to try.
"""

import os
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_clwpo.common.env_checker import check_multi_agent_env, multi_agent_layout
from sb3_clwpo.common.vec_env import MultiAgentLayout

T = TypeVar("T")

# ValueErrors of our own checks during ``load``: their messages already name the problem and the fix.
_LOAD_CHECK_MESSAGES = ("does not match", "do not match", "batch_size")


def check_learning_rate(learning_rate: Any, example: str) -> None:
    """A learning rate must be a float or a schedule; ``example`` is the algorithm's default, quoted in the fix."""
    if isinstance(learning_rate, bool) or not (isinstance(learning_rate, int | float) or callable(learning_rate)):
        raise ValueError(
            f"learning_rate must be a float or a schedule (a callable of the remaining progress), got "
            f"{learning_rate!r} ({type(learning_rate).__name__}); pass e.g. learning_rate={example}."
        )


def check_number(
    name: str,
    value: Any,
    minimum: float = 0,
    strict: bool = False,
    integer: bool = False,
    allow_none: bool = False,
    hint: str = "",
) -> None:
    """
    Raise a ``ValueError`` naming ``name`` unless ``value`` is a finite number (an int with ``integer``; never a bool)
    at least ``minimum`` (above it with ``strict``), or None where ``allow_none``.

    :param hint: Appended to the requirement in the message, e.g. ``" (the reference uses 15)"``
    """
    if allow_none and value is None:
        return
    kinds = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    number = not isinstance(value, bool) and isinstance(value, kinds) and bool(np.isfinite(value))
    if not number or (value <= minimum if strict else value < minimum):
        kind = "an int" if integer else "a finite number"
        none = " or None" if allow_none else ""
        raise ValueError(f"{name} must be {kind} {'>' if strict else '>='} {minimum}{none}{hint}, got {value!r}.")


def check_range(name: str, value: Any, low: float, high: float, hint: str) -> None:
    """Raise a ``ValueError`` naming ``name`` unless ``value`` is a number (never a bool) in ``[low, high]``."""
    if isinstance(value, bool) or not (isinstance(value, int | float | np.integer | np.floating) and low <= value <= high):
        raise ValueError(f"{name} must be a float in [{low}, {high}] ({hint}), got {value!r}.")


def check_finite(losses: dict[str, th.Tensor]) -> None:
    """Fail loudly on NaN/inf losses instead of silently corrupting every network."""
    for name, value in losses.items():
        if not bool(th.isfinite(value).all()):
            raise FloatingPointError(
                f"Loss {name!r} is {value.item()} at this update. Lower the learning rate, check the rewards for "
                "NaN/inf, or disable mixed precision (mixed_precision=False) to find the cause."
            )


class MultiAgentAlgorithmMixin:
    """
    Layout checks, team episode statistics, interruptible ``learn`` and a guarded ``load`` for SB3 algorithms.

    Put it before the SB3 base class (``class MAPPO(MultiAgentAlgorithmMixin, OnPolicyAlgorithm)``).
    """

    env_layout: MultiAgentLayout | None
    _learn_callback: BaseCallback | None
    # The policy_kwargs that load a save of an earlier release whose default sizes differ (shown by ``load``'s error).
    earlier_sizes_hint: ClassVar[str] = ""
    # Policy settings whose default changed, with the value a save that predates the setting was trained with:
    # ``load`` gives such a save that value, so it rebuilds the networks it holds.
    earlier_policy_defaults: ClassVar[dict[str, Any]] = {}
    num_timesteps: int
    n_envs: int
    verbose: int
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]]

    @property
    def n_agents(self) -> int:
        assert self.env_layout is not None, "The model has no env layout (load it with an env or from a file)."
        return self.env_layout.n_agents

    def _check_layout(self, env: VecEnv, name: str = "The env") -> MultiAgentLayout:
        """
        ``env``'s layout; an env of another task is refused (same spaces are not enough: pistonball_5 and _6 share them).

        :param name: What the error calls ``env`` (``"eval_env"`` for an evaluation callback's)
        """
        saved, new = self.env_layout, multi_agent_layout(env)
        if saved is None:
            return new
        for field in ("task", "n_agents", "agent_ids", "observation_space", "action_space"):
            if getattr(saved, field) != getattr(new, field):
                raise ValueError(
                    f"{name} does not match the model: {field} is {getattr(new, field)!r}, the model was trained with "
                    f"{getattr(saved, field)!r} (task {saved.task!r}). Pass an env built with "
                    f"`make_vec_env({saved.task!r}, ...)` with the same image size, frame stack and action type."
                )
        return new

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        # SB3 says only "Policy <name> unknown"; name the choices, since "CNNPolicy" and "CnnPolicy" look alike.
        if policy_name not in self.policy_aliases:
            choices = ", ".join(repr(name) for name in self.policy_aliases)
            raise ValueError(f"policy must be one of {choices} or a policy class, got {policy_name!r}.")
        return self.policy_aliases[policy_name]

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        layout = self._check_layout(env)  # type: ignore[arg-type]
        if layout.n_copies * layout.n_agents != self.n_envs:
            # SB3 asserts this with flat env counts ("5 != 10"); say it in copies, and what to do instead.
            raise ValueError(
                f"set_env needs the model's number of env copies: the env has n_copies={layout.n_copies} "
                f"({layout.n_agents} agents each), the model {self.n_envs // layout.n_agents}. For another number, "
                f"save the model and load it with the new env: `{type(self).__name__}.load(path, env=env)`."
            )
        super().set_env(env, force_reset=force_reset)  # type: ignore[misc]
        self.env_layout = layout
        self._on_new_episodes(True)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        # SB3 would run no step for a negative budget and say nothing.
        check_number("total_timesteps", total_timesteps, hint=" (agent-steps, SB3's num_timesteps)")
        total_timesteps, learn_callback = super()._setup_learn(  # type: ignore[misc]
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._learn_callback = learn_callback
        # With reset_num_timesteps, SB3 has just reset the env (and _last_episode_starts).
        self._on_new_episodes(reset_num_timesteps)
        return total_timesteps, learn_callback

    def _on_new_episodes(self, reset: bool) -> None:
        """
        Drop the per-env state an algorithm carries between steps (recurrent state, active masks).

        :param reset: The env was just reset (or replaced); False when ``learn`` continues the current episodes
        """

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: th.device | str = "auto") -> None:
        """
        SB3's ``set_parameters`` (which ``load`` calls); then every optimizer of the policy runs the implementation that
        the policy's ``optimizer_kwargs`` ask for (``fused`` Adam by default, ``fused_optimizer_kwargs``). A loaded
        optimizer state carries the options it was saved with, so a model saved before Adam was fused here would
        otherwise keep PyTorch's slower for-loop step.
        """
        super().set_parameters(load_path_or_dict, exact_match, device)  # type: ignore[misc]
        policy = self.policy  # type: ignore[attr-defined]
        kwargs = getattr(policy, "optimizer_kwargs", None) or {}
        for optimizer in [value for value in vars(policy).values() if isinstance(value, th.optim.Optimizer)]:
            for group in optimizer.param_groups:
                group["fused"], group["foreach"] = kwargs.get("fused"), kwargs.get("foreach")

    @classmethod
    def load(cls, path: Any, env: GymEnv | None = None, *args: Any, **kwargs: Any) -> Any:
        """
        SB3's ``load``, with the env layout checked and a clear error for files that are not a save of this class.

        **Security:** SB3 save files hold cloudpickled Python objects (the policy class, schedules, spaces), so
        loading a zip from an untrusted source can run arbitrary code. Load only files you or someone you trust
        wrote; to share a model safely, share ``model.policy.state_dict()`` (loaded with
        ``torch.load(..., weights_only=True)``) and the constructor arguments instead.
        """
        if env is not None:
            check_multi_agent_env(env)
        if cls.earlier_policy_defaults and isinstance(path, str | os.PathLike) and not args and "custom_objects" not in kwargs:
            kwargs["custom_objects"] = _earlier_policy_kwargs(path, cls.earlier_policy_defaults)
        try:
            return super().load(path, env, *args, **kwargs)  # type: ignore[misc]
        except FileNotFoundError:
            raise
        except (KeyError, ValueError, RuntimeError, OSError, EOFError) as error:
            if isinstance(error, ValueError) and any(message in str(error) for message in _LOAD_CHECK_MESSAGES):
                raise  # an env of another task or copy count: the message already names the problem and the fix
            if isinstance(error, RuntimeError) and "size mismatch" in str(error):
                # A sound file whose networks were built with other sizes (e.g. saved under an earlier release's
                # defaults): PyTorch lists every tensor, so show the first and name the way to load it.
                first = next(line.strip() for line in str(error).splitlines() if "size mismatch" in line)
                raise ValueError(
                    f"Could not load {cls.__name__} from {path!r}: its networks have other sizes than the ones this "
                    f"version builds from the saved policy_kwargs ({first} ...). If it was saved with an earlier "
                    f"release's defaults, pass the sizes it was trained with: {cls.__name__}.load(path, "
                    f'custom_objects={{"policy_kwargs": {{...}}}}){cls.earlier_sizes_hint}.'
                ) from error
            raise ValueError(
                f"Could not load {cls.__name__} from {path!r}: the file is corrupted or not a {cls.__name__} save "
                f"({type(error).__name__}: {error}). Save it again with `model.save(path)`."
            ) from error

    def _interruptible(self, learn: Callable[[], T]) -> T:
        """Run ``learn``; on ``KeyboardInterrupt`` close the callbacks and re-raise, leaving the model intact."""
        try:
            return learn()
        except KeyboardInterrupt:
            # Close the progress bar and callbacks; the networks (and any replay buffer) are left intact so the
            # caller can still `model.save(...)` what was learned so far.
            if self._learn_callback is not None:
                self._learn_callback.on_training_end()
            if self.verbose >= 1:
                print(f"Training interrupted at {self.num_timesteps} timesteps; the model can still be saved.")
            raise

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        """SB3's, on the team records only: one per finished copy, even when a ``VecMonitor`` adds one per agent."""
        n_agents = self.n_agents
        team_infos = [
            {"episode": info["team_episode"], **({"is_success": info["is_success"]} if "is_success" in info else {})}
            if "team_episode" in info
            else {}
            for info in infos[::n_agents]
        ]
        super()._update_info_buffer(team_infos, None if dones is None else dones[::n_agents])  # type: ignore[misc]


def _earlier_policy_kwargs(path: Any, defaults: dict[str, Any]) -> dict[str, Any] | None:
    """``custom_objects`` that give a save the ``defaults`` its ``policy_kwargs`` lack (None: nothing to add)."""
    try:
        data, _, _ = load_from_zip_file(path, load_data=True, device="cpu", print_system_info=False)
    except (KeyError, ValueError, RuntimeError, OSError, EOFError):
        return None  # load itself then reports the file
    policy_kwargs = (data or {}).get("policy_kwargs")
    if not isinstance(policy_kwargs, dict):
        return None
    missing = {key: value for key, value in defaults.items() if key not in policy_kwargs}
    return {"policy_kwargs": {**policy_kwargs, **missing}} if missing else None
