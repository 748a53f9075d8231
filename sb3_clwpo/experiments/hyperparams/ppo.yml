# SB3 PPO with parameter sharing (one policy over all agents, SuperSuit's pipeline): the outside
# reference. `env` goes to the SuperSuit pipeline (same observations as the package's algorithms get),
# `eval` to TeamEvalCallback, every other key to stable_baselines3.PPO(...).
# Algorithm settings: the RL Baselines3 Zoo's Atari PPO (also used by benchmarks/throughput.py for
# n_steps, batch_size, n_epochs and learning_rate). CnnPolicy on the pixel tasks; pursuit's grid takes
# MlpPolicy (image_size and grayscale apply to pixel frames only).
default:
  policy: CnnPolicy
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: 2.5e-4
  clip_range: 0.1
  ent_coef: 0.01
  vf_coef: 0.5
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
  eval:
    eval_freq: 2000  # callback calls, i.e. steps of the vectorised env (all copies at once)
    n_eval_episodes: 4

pistonball_5:
  env:
    max_cycles: 125
pistonball_6:
  env:
    max_cycles: 125
pistonball:
  env:
    max_cycles: 125
cooperative_pong:
  env:
    max_cycles: 900
# The 7x7x3 grid is not an image (SB3's CnnPolicy needs 36x36 frames): MlpPolicy, on the flattened stack.
pursuit:
  policy: MlpPolicy
  env:
    max_cycles: 500
