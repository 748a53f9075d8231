"""
A short MASAC run on pistonball_5 (5 pistons, 64x64 grayscale, discrete actions), then a deterministic
team evaluation on a separate env, against the random policy on the same evaluation seeds.

    python examples/quickstart.py [--timesteps 20000]
"""

import argparse
import time

import numpy as np

from sb3_clwpo import MASAC, evaluate_team_policy, make_vec_env


class RandomTeam:
    """Uniformly random actions, with SB3's predict signature."""

    def __init__(self, env) -> None:
        self.env = env

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        return np.array([self.env.action_space.sample() for _ in range(len(obs))]), state


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--timesteps", type=int, default=20_000, help="agent-steps (5 per team step)")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = make_vec_env("pistonball_5", n_envs=2, seed=args.seed, frame_stack=2)
    model = MASAC("CnnPolicy", env, learning_starts=2_500, buffer_size=20_000, verbose=1, seed=args.seed)
    start = time.time()
    model.learn(args.timesteps, log_interval=10, progress_bar=True)
    print(f"trained {model.num_timesteps} agent-steps in {time.time() - start:.0f} s")

    for name, agent in (("MASAC", model), ("random", None)):
        eval_env = make_vec_env("pistonball_5", n_envs=1, seed=1_000 + args.seed, frame_stack=2)
        returns, lengths = evaluate_team_policy(agent or RandomTeam(eval_env), eval_env, args.eval_episodes)
        print(
            f"{name:>6}: team return {returns.mean():7.2f} +/- {returns.std():5.2f}, "
            f"episode steps {lengths.mean():6.1f} +/- {lengths.std():5.1f} (lower is better) over {len(returns)} episodes"
        )


if __name__ == "__main__":
    main()
