# CLWPO hyperparameters: a `default` entry and one entry per task, merged over the default.
# `env` goes to sb3_clwpo.make_vec_env (copies, frame stack, image size, PettingZoo kwargs),
# `eval` to TeamEvalCallback, every other key to CLWPO(...). Unlisted keys keep CLWPO's defaults
# (seq_len 16, adaptive rollouts, contrastive representation, model_free_weight 1).
# The `cpu` protocol runs with these settings (benchmarks/results/cpu).
default:
  policy: CnnPolicy
  batch_size: 16  # sequences of seq_len steps
  buffer_size: 50000
  learning_starts: 5000
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
  eval:
    eval_freq: 2000  # callback calls, i.e. steps of the vectorised env (all copies at once)
    n_eval_episodes: 4

# The paper's settings: 125 cycles on pistonball, PettingZoo's time limits elsewhere. On pistonball, 4x the updates
# after learning_starts, falling to 1x over 1000 env steps, reached the 31-step target in 56-73 episodes where the
# plain schedule took 87 to more than 100 (docs/experiments.md#where-the-update-work-pays).
pistonball_5:
  update_boost: [4, 1000]
  env:
    max_cycles: 125
pistonball_6:
  update_boost: [4, 1000]
  env:
    max_cycles: 125
pistonball:
  update_boost: [4, 1000]
  env:
    max_cycles: 125
# Pong's critics rank the actions only at MASAC's update rate and temperatures (docs/experiments.md, screens
# 28-39): one update per env step, temperatures learning at the actors' rate towards 0.89 log 3.
cooperative_pong:
  train_freq: 1
  target_entropy: 0.9778
  ent_coef_learning_rate: null
  env:
    max_cycles: 900
pursuit:
  env:
    max_cycles: 500
