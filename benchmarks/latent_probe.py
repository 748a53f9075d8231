"""
What do the learned per-agent features encode on cooperative pong?

On the ``cpu`` protocol MASAC learns cooperative pong and CLWPO does not: CLWPO's policies keep an entropy
near ln 3 for the whole run. Each CLWPO agent acts on its local latent (the posterior mean of Eq. 6), whose
encoder learns from the CVB (Eq. 7) only; MASAC's encoder learns from the critics' TD loss. This probe asks
whether the local latents carry what a paddle needs: the ball's position, and its own paddle's height
relative to the ball.

It collects ``--steps`` env steps of a uniform random policy (the same frames for every model), records the
game state after each step (ball centre, paddle centres, in screen pixels), and fits ridge regressions
(features -> one game-state quantity, ridge strength chosen on a held-out part of the first 70% of episodes)
from:

- the agent's preprocessed observation (the frames every model sees), average-pooled to 16x16 per frame;
- CLWPO's per-agent encoder output, GRU state and local-latent mean ``s^i_t`` (what its actor reads), and
  the noise-free global latent ``Posterior.policy_global`` (what its critics read);
- MASAC's per-agent encoder features (what its actor reads; the encoder learns from the critics).

It prints the R^2 on the last 30% of episodes (1: decodable by a linear read-out; 0: no better than the mean).

Usage::

    python benchmarks/latent_probe.py \\
        --clwpo benchmarks/results/cpu/clwpo/cooperative_pong/seed_0/model.zip \\
        --masac benchmarks/results/cpu/masac/cooperative_pong/seed_0/model.zip \\
        > benchmarks/results/latent_probe_pong.txt

(The models are the ``cpu`` runs' final models, which are not committed: rerun the runs to get them.)
"""

import argparse
import time
from typing import Any

import numpy as np
import torch as th

from sb3_clwpo import CLWPO, MASAC, make_vec_env
from sb3_clwpo.common.envs import MultiAgentVecEnv


def pong_state(env: MultiAgentVecEnv) -> list[float]:
    """Ball centre (x, y) and the two paddles' centre heights of the first copy, in screen pixels."""
    game: Any = env.venv.vec_envs[0].par_env
    while hasattr(game, "env") or hasattr(game, "aec_env"):
        game = getattr(game, "env", None) or game.aec_env
    ball = game.ball._rect
    return [float(ball.centerx), float(ball.centery), float(game.p0.rects[0].centery), float(game.p1.rects[0].centery)]


def collect(steps: int, seed: int) -> dict[str, np.ndarray]:
    """Random-policy frames of one env copy with the ``cpu`` protocol's preprocessing and the game state."""
    env = make_vec_env("cooperative_pong", n_envs=1, seed=seed, frame_stack=2, image_size=64, max_cycles=900)
    env.action_space.seed(seed)
    obs = env.reset()
    frames, actions, is_first, states, episode = [], [], [], [], []
    first, current = True, 0
    for _ in range(steps):
        action = np.array([env.action_space.sample() for _ in range(env.num_envs)])
        frames.append(np.asarray(obs))
        states.append(pong_state(env))
        is_first.append(first)
        episode.append(current)
        actions.append(action)
        obs, _, dones, _ = env.step(action)
        first = bool(dones[0])
        current += int(first)
    env.close()
    return {
        "obs": np.stack(frames),  # (T, n, C, H, W) uint8
        "actions": np.stack(actions),  # (T, n)
        "is_first": np.array(is_first, dtype=np.float32),
        "episode": np.array(episode),
        "state": np.array(states, dtype=np.float64),
    }


def previous_actions(data: dict[str, np.ndarray]) -> np.ndarray:
    """``a_{t-1}`` per row, zero at episode starts (the replay buffer's row layout)."""
    prev = np.zeros_like(data["actions"])
    prev[1:] = data["actions"][:-1]
    prev[data["is_first"] == 1] = 0
    return prev


@th.no_grad()
def clwpo_features(model: CLWPO, data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The posterior's per-agent encoder output, GRU state and local-latent mean ``(T, n, .)`` and its
    noise-free global latent ``(T, G)``, from one pass over the whole collection."""
    policy = model.policy
    obs = th.as_tensor(data["obs"]).unsqueeze(0)
    prev = policy.head.encode(th.as_tensor(previous_actions(data)).unsqueeze(0))
    is_first = th.as_tensor(data["is_first"]).unsqueeze(0)
    is_first[:, 0] = 1.0
    with policy.autocast():
        posterior = policy.representation.observe(obs, prev, is_first)
    fields = {"embed": posterior.embed, "hidden": posterior.hidden, "local": posterior.local_mean}
    features = {name: value[0].float().numpy().astype(np.float64) for name, value in fields.items()}
    features["global"] = posterior.policy_global[0].float().numpy().astype(np.float64)
    return features


@th.no_grad()
def masac_features(model: MASAC, data: dict[str, np.ndarray]) -> np.ndarray:
    """Encoder features ``(T, n, F)``, in chunks."""
    obs = th.as_tensor(data["obs"])
    return np.concatenate([model.policy.encode(chunk).numpy() for chunk in obs.split(512)])


def ridge_r2(x: np.ndarray, targets: list[np.ndarray], train: np.ndarray, test: np.ndarray) -> list[float]:
    """
    Test R^2 of a ridge regression from ``x`` to each target, the strength of each picked on the last fifth of
    ``train`` (by episode order).
    """
    x = (x - x[train].mean(0)) / (x[train].std(0) + 1e-6)
    fit, val = train[: int(0.8 * len(train))], train[int(0.8 * len(train)) :]
    strengths = [len(fit) * 10.0**k for k in range(-6, 2)]

    def solver(rows: np.ndarray, out: np.ndarray) -> Any:
        values, vectors = np.linalg.eigh(x[rows].T @ x[rows])
        projected_out = x[out] @ vectors

        def predictions(y: np.ndarray) -> list[np.ndarray]:
            projected = vectors.T @ (x[rows].T @ (y[rows] - y[rows].mean()))
            return [projected_out @ (projected / (values + s)) + y[rows].mean() for s in strengths]

        return predictions

    def r2(prediction: np.ndarray, y: np.ndarray) -> float:
        return float(1.0 - ((y - prediction) ** 2).sum() / ((y - y.mean()) ** 2).sum())

    on_val, on_test = solver(fit, val), solver(train, test)
    scores = []
    for y in targets:
        best = int(np.argmax([r2(p, y[val]) for p in on_val(y)]))
        scores.append(r2(on_test(y)[best], y[test]))
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clwpo", required=True, help="a CLWPO cooperative_pong model.zip")
    parser.add_argument("--masac", required=True, help="a MASAC cooperative_pong model.zip")
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()

    start = time.perf_counter()
    data = collect(args.steps, args.seed)
    episodes = data["episode"]
    cut = np.quantile(np.unique(episodes), 0.7)
    train, test = np.flatnonzero(episodes <= cut), np.flatnonzero(episodes > cut)
    print(
        f"cooperative_pong: {args.steps} random-policy steps, {episodes.max() + 1} episodes "
        f"({len(train)} train rows, {len(test)} test rows), collected in {time.perf_counter() - start:.0f} s"
    )

    clwpo = CLWPO.load(args.clwpo, device="cpu")
    masac = MASAC.load(args.masac, device="cpu")
    latents = clwpo_features(clwpo, data)
    masac_feats = masac_features(masac, data).astype(np.float64)
    # Pixels average-pooled 4x4 (16x16 per stacked frame): a linear read-out of the raw frames as a reference.
    obs = data["obs"].astype(np.float64) / 255.0
    pooled = obs.reshape(*obs.shape[:3], 16, 4, 16, 4).mean(axis=(4, 6)).reshape(*obs.shape[:2], -1)
    ball_x, ball_y, paddles = data["state"][:, 0], data["state"][:, 1], data["state"][:, 2:]

    print("\nTest R^2 of ridge read-outs (rows: agent and features; columns: game-state quantity)")
    print("  agent    | features              | dims | ball x | ball y | own paddle y | ball y - own paddle y")
    for agent, name in enumerate(["paddle_0", "paddle_1"]):
        targets = [ball_x, ball_y, paddles[:, agent], ball_y - paddles[:, agent]]
        sources = {
            "pixels (4x4 pooled)": pooled[:, agent],
            "CLWPO encoder": latents["embed"][:, agent],
            "CLWPO GRU state": latents["hidden"][:, agent],
            "CLWPO local (actor)": latents["local"][:, agent],
            "CLWPO global (critic)": latents["global"],
            "MASAC encoder (actor)": masac_feats[:, agent],
        }
        for label, features in sources.items():
            row = " | ".join(f"{score:6.3f}" for score in ridge_r2(features, targets, train, test))
            print(f"  {name:8s} | {label:21s} | {features.shape[1]:4d} | {row}", flush=True)
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
