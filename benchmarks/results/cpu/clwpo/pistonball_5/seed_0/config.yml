algo: clwpo
task: pistonball_5
seed: 0
episodes: 300
hyperparams:
  policy: CnnPolicy
  batch_size: 16
  buffer_size: 50000
  learning_starts: 5000
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
    max_cycles: 125
  eval:
    eval_freq: 2000
    n_eval_episodes: 4
versions:
  sb3_clwpo: 0.1.0a0
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  python: 3.11.7
