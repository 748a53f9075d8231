# The timing pilot of the `cpu` protocol: every run of `cpu` on seed 0 only, at 300 episodes (the
# fewest the protocol allows). Its wall-clock times set the `cpu` protocol's episode count.
#
#     python -m sb3_clwpo.experiments sweep cpu_pilot --log-folder benchmarks/results/cpu_pilot
episodes: 300
seeds: [0]
groups:  # the `cpu` protocol's, MAMBA's sizes included
  - algos: [clwpo, masac, ppo, mappo]
    tasks: [pistonball_5, cooperative_pong]
  - algos: [mamba]
    tasks: [pistonball_5, cooperative_pong]
    hyperparams:
      batch_size: 8
      seq_len: 20
      imagination_batch_size: 64
      train_freq: [2, episode]
      gradient_steps: 1
      world_model_gradient_steps: 1
