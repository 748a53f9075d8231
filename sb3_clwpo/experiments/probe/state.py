"""
Game-state readers of ``probe`` and the ridge read-outs of their variables from a model's features.

A task's decision variables are read from the PettingZoo game under an env copy. A reader returns one row per
agent (in ``possible_agents`` order) of its ``variables``, in screen pixels, for the state the current observation
shows (read it after ``reset`` / ``step`` and before the next step; SuperSuit resets a finished copy inside
``step``, so the state after a final step is the next episode's first).

- ``cooperative_pong``: ball centre x and y, the agent's own paddle centre height, and ball y minus it;
- pistonball (``pistonball_5``, ``pistonball_6``, ``pistonball``): ball centre x and y, the height of the
  agent's own piston (its top; smaller is higher), the ball's x offset from the centre of the agent's own
  piston, and its absolute value. The offset is ball x shifted by a constant per agent, so its R^2 equals
  ball x's; the absolute offset (is the ball above me?) is not linear in ball x.

``ridge_r2`` fits the read-outs (the ridge regression of the former ``benchmarks/latent_probe.py``).
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_clwpo.common.vec_env import MultiAgentVecEnv

# Wrappers between SuperSuit's per-copy env and the game: preprocessing, order enforcing, AEC <-> parallel.
_MAX_WRAPPERS = 32


@dataclass(frozen=True)
class StateReader:
    """
    The decision variables of one task.

    :param variables: Keys of the variables (the JSON report's names)
    :param labels: Their names in the printed report
    :param attributes: Attributes the game object has (how ``find_game`` recognises it under the wrappers)
    :param read: ``game -> (n_agents, len(variables))`` float64
    """

    variables: tuple[str, ...]
    labels: tuple[str, ...]
    attributes: tuple[str, ...]
    read: Callable[[Any], np.ndarray]

    def __call__(self, env: MultiAgentVecEnv, copy: int = 0) -> np.ndarray:
        """The variables of copy ``copy`` of ``env`` (an in-process env: ``num_cpus`` 0 or 1)."""
        return self.read(find_game(env, self.attributes, copy))


def find_game(env: MultiAgentVecEnv, attributes: tuple[str, ...], copy: int = 0) -> Any:
    """
    The object under copy ``copy``'s wrappers that has every one of ``attributes`` (the PettingZoo ``raw_env``
    or the game it holds).

    :raises ValueError: The copies run in worker processes, or no wrapped object has the attributes
    """
    vec_envs = getattr(env.venv, "vec_envs", None)
    if vec_envs is None:
        raise ValueError(
            "The game state can only be read from an env whose copies run in this process; "
            "build it with num_cpus=0 (make_vec_env's default)."
        )
    game: Any = vec_envs[copy].par_env
    for _ in range(_MAX_WRAPPERS):
        if all(name in vars(game) for name in attributes):
            return game
        inner = vars(game).get("env") or vars(game).get("aec_env")
        if inner is None:
            break
        game = inner
    raise ValueError(f"No object under {env.task!r}'s wrappers has the attributes {list(attributes)}.")


def _pong(game: Any) -> np.ndarray:
    ball = game.ball._rect
    ball_x, ball_y = float(ball.centerx), float(ball.centery)
    paddles = [float(game.p0.rects[0].centery), float(game.p1.rects[0].centery)]
    return np.array([[ball_x, ball_y, paddle, ball_y - paddle] for paddle in paddles], dtype=np.float64)


def _pistonball(game: Any) -> np.ndarray:
    ball_x, ball_y = (float(value) for value in game.ball.position)
    rows = []
    for index, piston in enumerate(game.pistonList):
        centre = game.wall_width + game.piston_width * (index + 0.5)
        rows.append([ball_x, ball_y, float(piston.position[1]), ball_x - centre, abs(ball_x - centre)])
    return np.array(rows, dtype=np.float64)


PONG = StateReader(
    ("ball_x", "ball_y", "own_paddle_y", "ball_y_minus_own_paddle_y"),
    ("ball x", "ball y", "own paddle y", "ball y - own paddle y"),
    ("ball", "p0", "p1"),
    _pong,
)
PISTONBALL = StateReader(
    ("ball_x", "ball_y", "own_piston_y", "ball_x_minus_own_piston_x", "abs_ball_x_minus_own_piston_x"),
    ("ball x", "ball y", "own piston y", "ball x - own piston x", "|ball x - own piston x|"),
    ("ball", "pistonList"),
    _pistonball,
)
READERS: dict[str, StateReader] = {
    "cooperative_pong": PONG,
    "pistonball_5": PISTONBALL,
    "pistonball_6": PISTONBALL,
    "pistonball": PISTONBALL,
}


def state_reader(task: str) -> StateReader | None:
    """The reader of ``task``, or None for tasks without one (``pursuit``)."""
    return READERS.get(task)


def screen_width(env: MultiAgentVecEnv, copy: int = 0) -> float:
    """Width in pixels of the game screen of ``env``'s copy ``copy`` (cooperative pong or pistonball)."""
    reader = state_reader(env.task)
    if reader is None:
        raise ValueError(f"Task {env.task!r} has no state reader; readers exist for {sorted(READERS)}.")
    game = find_game(env, reader.attributes, copy)
    return float(game.area.width if reader is PONG else game.screen_width)


def r2_score(prediction: np.ndarray, y: np.ndarray) -> float:
    """``1 - SS_res / SS_tot``; nan when ``y`` is constant."""
    total = ((y - y.mean()) ** 2).sum()
    return float(1.0 - ((y - prediction) ** 2).sum() / total) if total > 0 else float("nan")


def ridge_r2(x: np.ndarray, targets: list[np.ndarray], train: np.ndarray, test: np.ndarray) -> list[float]:
    """
    Test R^2 of a ridge regression from ``x`` (rows, D) to each target, the strength of each picked on the last
    fifth of ``train`` (by row order). With more dimensions than rows it solves the same ridge in its dual form.

    Dimensions that (nearly) do not vary over the training rows are left out: a ridge cannot learn anything from
    them, and standardising them would turn, e.g., a ReLU unit that only wakes up in the test episodes into an
    arbitrarily large input (R^2 in the thousands below zero).
    """
    std = x[train].std(0)
    keep = std > 1e-3 * max(float(std.mean()), 1e-12)
    if not keep.any():
        return [float("nan")] * len(targets)
    x = (x[:, keep] - x[train][:, keep].mean(0)) / std[keep]
    fit, val = train[: int(0.8 * len(train))], train[int(0.8 * len(train)) :]
    strengths = [len(fit) * 10.0**k for k in range(-6, 2)]

    def solver(rows: np.ndarray, out: np.ndarray) -> Any:
        a, b = x[rows], x[out]
        primal = a.shape[1] <= a.shape[0]
        values, vectors = np.linalg.eigh(a.T @ a if primal else a @ a.T)
        left = b @ vectors if primal else (b @ a.T) @ vectors

        def predictions(y: np.ndarray) -> list[np.ndarray]:
            centred = y[rows] - y[rows].mean()
            projected = vectors.T @ (a.T @ centred if primal else centred)
            return [left @ (projected / (values + s)) + y[rows].mean() for s in strengths]

        return predictions

    on_val, on_test = solver(fit, val), solver(train, test)
    scores = []
    for y in targets:
        val_scores = np.array([r2_score(p, y[val]) for p in on_val(y)])
        best = int(np.nanargmax(val_scores)) if np.isfinite(val_scores).any() else len(strengths) - 1
        scores.append(r2_score(on_test(y)[best], y[test]))
    return scores
