"""
The Python API end to end: train CLWPO (or MASAC) with SB3 callbacks, save, load, and act with the recurrent state.

    python examples/train.py --algo clwpo --task pistonball_5 --episodes 100 --out logs/example

For experiments (run folders with config, command, per-episode log, evaluations and model, resumable sweeps,
tables and plots) use the CLI instead; it is what the committed results were made with:

    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed 0 --episodes 300 --log-folder logs
"""

import argparse
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

from sb3_clwpo import CLWPO, MASAC, TeamEvalCallback, make_vec_env
from sb3_clwpo.common.callbacks import StopTrainingOnTeamEpisodes, TeamEpisodeLogger


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="clwpo", choices=["clwpo", "masac"])
    parser.add_argument("--task", default="pistonball_5")
    parser.add_argument("--episodes", type=int, default=100, help="team episodes to train for")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="logs/example")
    args = parser.parse_args()
    out = Path(args.out)

    env = make_vec_env(args.task, n_envs=4, seed=args.seed, frame_stack=2)  # 4 copies x n agents SB3 envs
    eval_env = make_vec_env(args.task, n_envs=1, seed=args.seed + 10_000, frame_stack=2)
    algo = {"clwpo": CLWPO, "masac": MASAC}[args.algo]
    model = algo("CnnPolicy", env, buffer_size=50_000, verbose=1, seed=args.seed)
    callbacks = CallbackList(
        [
            TeamEpisodeLogger(str(out / "episodes.csv")),  # one row per team episode
            TeamEvalCallback(eval_env, eval_freq=2_000, log_path=str(out), best_model_save_path=str(out)),
            CheckpointCallback(save_freq=10_000, save_path=str(out / "checkpoints")),
            StopTrainingOnTeamEpisodes(args.episodes),
        ]
    )
    # The timestep budget is never reached: StopTrainingOnTeamEpisodes ends training.
    model.learn(10**9, callback=callbacks, log_interval=10, progress_bar=True)
    model.save(out / "model")

    loaded = algo.load(out / "model", env=env)
    obs, state = env.reset(), None
    starts = np.ones(env.num_envs, dtype=bool)
    for _ in range(10):  # CLWPO carries each agent's GRU state; MASAC passes state through as None
        actions, state = loaded.predict(obs, state=state, episode_start=starts, deterministic=True)
        obs, _, starts, _ = env.step(actions)
    print(f"trained {model.num_timesteps} agent-steps; model, evaluations and episode log in {out}")


if __name__ == "__main__":
    main()
