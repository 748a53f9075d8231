"""
Train MASAC or CLWPO on a task for a number of team episodes and log every episode.

    python examples/train.py --algo masac --task pistonball_5 --episodes 300 --seed 0 --out runs/masac
    python examples/train.py --algo clwpo --task pistonball_5 --episodes 300 --seed 0 --out runs/clwpo

Both algorithms see the same env (copies, frame stack, image size, seeds) and use their own defaults otherwise.

Writes into ``--out``: ``config.json`` (every setting and the command), ``episodes.csv`` (episode,
steps, team_return, env_steps, wall_seconds), ``evaluations.npz`` (deterministic team evaluations on a
separate env), ``model.zip`` and ``summary.json`` (mean episode steps of the last 50 episodes).
"""

import argparse
import json
import os
import sys
import time

import numpy as np
from stable_baselines3.common.callbacks import CallbackList

from sb3_clwpo import CLWPO, MASAC, TeamEvalCallback, make_vec_env
from sb3_clwpo.common.callbacks import StopTrainingOnTeamEpisodes, TeamEpisodeLogger


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="masac", choices=["masac", "clwpo"])
    parser.add_argument("--task", default="pistonball_5")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=4, help="env copies")
    parser.add_argument("--frame-stack", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=None, help="default: the algorithm's")
    parser.add_argument("--train-freq", type=int, default=None, help="env steps between updates; default: the algorithm's")
    parser.add_argument("--buffer-size", type=int, default=50_000)
    parser.add_argument("--learning-starts", type=int, default=5_000, help="agent-steps of random actions")
    parser.add_argument("--eval-freq", type=int, default=2_000, help="env steps (all copies) between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=4)
    parser.add_argument("--out", default="logs/masac")
    parser.add_argument("--no-progress-bar", action="store_true")
    args = parser.parse_args()

    os.makedirs(args.out, exist_ok=True)
    config = {**vars(args), "command": " ".join([sys.executable.split("/")[-1], *sys.argv])}
    env_kwargs = {"image_size": args.image_size, "frame_stack": args.frame_stack}
    env = make_vec_env(args.task, n_envs=args.n_envs, seed=args.seed, **env_kwargs)
    eval_env = make_vec_env(args.task, n_envs=1, seed=args.seed + 10_000, **env_kwargs)
    algo_class = {"masac": MASAC, "clwpo": CLWPO}[args.algo]
    batch_size = args.batch_size or {"masac": 128, "clwpo": 16}[args.algo]
    model = algo_class(
        "CnnPolicy",
        env,
        batch_size=batch_size,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        seed=args.seed,
        **({} if args.train_freq is None else {"train_freq": args.train_freq}),
        verbose=0,
    )
    keys = ["learning_rate", "batch_size", "gamma", "tau", "ent_coef", "target_entropy_value", "train_freq"]
    keys += ["use_mixed_precision", "policy_kwargs"]
    if args.algo == "clwpo":
        keys += ["seq_len", "rollout_length", "rollout_k", "model_free_weight", "imagination_batch_size", "lam", "value_tau"]
    config["algo_params"] = {key: repr(getattr(model, key)) for key in keys}
    with open(os.path.join(args.out, "config.json"), "w") as file:
        json.dump(config, file, indent=2)
    callbacks = CallbackList(
        [
            TeamEpisodeLogger(os.path.join(args.out, "episodes.csv")),
            TeamEvalCallback(
                eval_env, n_eval_episodes=args.eval_episodes, eval_freq=args.eval_freq, log_path=args.out, verbose=0
            ),
            StopTrainingOnTeamEpisodes(args.episodes),
        ]
    )
    start = time.time()
    model.learn(10**9, callback=callbacks, progress_bar=not args.no_progress_bar)
    model.save(os.path.join(args.out, "model"))
    data = np.genfromtxt(os.path.join(args.out, "episodes.csv"), delimiter=",", names=True)
    summary = {
        "episodes": len(data),
        "mean_steps_last_50": float(np.mean(data["steps"][-50:])),
        "mean_return_last_50": float(np.mean(data["team_return"][-50:])),
        "mean_steps_first_50": float(np.mean(data["steps"][:50])),
        "env_steps": int(model.num_timesteps),
        "wall_seconds": round(time.time() - start, 1),
    }
    with open(os.path.join(args.out, "summary.json"), "w") as file:
        json.dump(summary, file, indent=2)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
