"""
Do CLWPO's critics see cooperative pong's lost-ball penalty?

CLWPO's logged Q-values stay near 0 on cooperative pong while its episodes last about 60 steps and end with a -10
penalty per agent, so the discounted returns of most states are negative. This probe plays ``--episodes`` episodes
with a trained model's own stochastic policy (as in training), runs the representation model over each episode to
get the critics' input ``s_t`` (``Posterior.policy_global``), and compares the first critic's ``Q(s_t, a_t)`` of the
actions taken with the discounted return that followed, ``G_t = sum_k gamma^k r_{t+1+k}`` (rewards only: the soft
target also adds an entropy bonus of ``alpha * H`` per step, so the temperatures ``alpha`` are printed), by steps before
the episode's end.

Usage::

    python benchmarks/critic_probe.py --clwpo benchmarks/results/cpu/clwpo/cooperative_pong/seed_0/model.zip

(The models are the runs' final models, which are not committed: rerun the runs to get them.)
"""

import argparse
import time

import numpy as np
import torch as th
from latent_probe import clwpo_features

from sb3_clwpo import CLWPO, make_vec_env


def play(model: CLWPO, episodes: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Episodes of one env copy with the ``cpu`` protocol's preprocessing: obs, actions, rewards, terminated."""
    env = make_vec_env("cooperative_pong", n_envs=1, seed=seed, frame_stack=2, image_size=64, max_cycles=900)
    obs, state, start = env.reset(), None, np.ones(env.num_envs, dtype=bool)
    played: list[dict[str, np.ndarray]] = []
    frames, actions, rewards = [], [], []
    while len(played) < episodes:
        action, state = model.predict(obs, state, start, deterministic=False)
        frames.append(np.asarray(obs))
        actions.append(action)
        obs, reward, dones, infos = env.step(action)
        rewards.append(reward)
        start = dones
        if dones[0]:
            truncated = bool(infos[0].get("TimeLimit.truncated", False))
            played.append(
                {
                    "obs": np.stack(frames),
                    "actions": np.stack(actions),
                    "rewards": np.stack(rewards).astype(np.float64),
                    "is_first": np.eye(1, len(frames), dtype=np.float32)[0],
                    "terminated": np.array(not truncated),
                }
            )
            frames, actions, rewards = [], [], []
    env.close()
    return played


@th.no_grad()
def q_taken(model: CLWPO, episode: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The first critic's ``Q(s_t, a_t)`` of the actions taken, ``(T, n)``, and its input ``s_t``, ``(T, G)``."""
    policy = model.policy
    # latent_probe's representation pass; its float64 copy of the fp32 latent converts back exactly.
    state = th.as_tensor(clwpo_features(model, episode)["global"], dtype=th.float32)
    actions = th.as_tensor(episode["actions"])
    q = policy.q_values(state, policy.head.encode(actions))[0].float()  # (T, n, n_actions)
    return q.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1).numpy(), state.numpy()


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_{t+1} + gamma G_{t+1}`` backwards over one episode (0 after its end), ``(T, n)``."""
    returns, following = np.zeros_like(rewards), np.zeros(rewards.shape[1])
    for t in range(len(rewards) - 1, -1, -1):
        following = rewards[t] + gamma * following
        returns[t] = following
    return returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clwpo", required=True, help="a CLWPO cooperative_pong model.zip")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    th.manual_seed(args.seed)
    start = time.time()
    model = CLWPO.load(args.clwpo, device="cpu")
    played = play(model, args.episodes, args.seed)
    q, states = zip(*(q_taken(model, episode) for episode in played), strict=True)
    g = [discounted_returns(episode["rewards"], model.gamma) for episode in played]
    to_end = np.concatenate([np.arange(len(x))[::-1] for x in q])  # steps left after step t
    q_all, g_all = np.concatenate(q), np.concatenate(g)
    lengths = [len(x) for x in q]
    terminated = sum(bool(episode["terminated"]) for episode in played)
    print(f"{args.clwpo}: {len(played)} episodes ({terminated} lost the ball), mean length {np.mean(lengths):.1f}")
    print(f"temperatures alpha: {np.round(model.log_ent_coef.detach().exp().numpy(), 4)}, gamma {model.gamma}\n")
    print("  steps before the end | rows | mean Q(s_t, a_t) | mean G_t | corr(Q, G) over agents and rows")
    for low, high in ((0, 0), (1, 4), (5, 14), (15, 29), (30, 59), (60, 10**6)):
        rows = (to_end >= low) & (to_end <= high)
        if rows.sum() < 2:
            continue
        # G_t is the same -10 on every last step: no correlation to report there.
        constant = np.ptp(g_all[rows]) == 0
        corr = "-" if constant else f"{np.corrcoef(q_all[rows].ravel(), g_all[rows].ravel())[0, 1]:.3f}"
        span = f"{low}-{high}" if high < 10**6 else f">= {low}"
        print(f"  {span:>20} | {rows.sum():4d} | {q_all[rows].mean():16.3f} | {g_all[rows].mean():8.3f} | {corr}")
    corr = np.corrcoef(q_all.ravel(), g_all.ravel())[0, 1]
    print(f"  {'all':>20} | {len(q_all):4d} | {q_all.mean():16.3f} | {g_all.mean():8.3f} | {corr:.3f}")
    s_all = np.concatenate(states)
    print(
        f"\ncritic input s_t ({s_all.shape[1]} dims): std over states per dim {s_all.std(0).mean():.4f} on average "
        f"(max {s_all.std(0).max():.4f}); |mean| per dim {np.abs(s_all.mean(0)).mean():.4f} on average"
    )
    print(f"\ntotal {time.time() - start:.0f} s")


if __name__ == "__main__":
    main()
