# MAPPO hyperparameters: a `default` entry and one entry per task, merged over the default.
# `env` goes to sb3_clwpo.make_vec_env (copies, frame stack, image size, PettingZoo kwargs),
# `eval` to TeamEvalCallback, every other key to MAPPO(...). Unlisted keys keep MAPPO's defaults, which are the
# reference implementation's (marlbenchmark/on-policy, onpolicy/config.py) for a feed-forward policy: clip 0.2
# (ratio and value), entropy 0.01, value coefficient 1, Huber delta 10, gradient norm 10, gamma 0.99,
# GAE lambda 0.95, value normalisation on, learning rate 5e-4. Frame stacking stands in for the reference's
# recurrent policy.
# Rollout and epochs are not the reference's (200 steps, 15 epochs of one minibatch, meant for vector
# observations): on pixels these reach the same 31-step target in a sixth of the time (docs/experiments.md,
# "MAPPO's pixel settings").
default:
  policy: CnnPolicy
  n_steps: 128  # steps of each copy per rollout
  batch_size: 64  # joint steps per minibatch (320 agent samples on pistonball_5): 8 minibatches of a rollout
  n_epochs: 4
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
  eval:
    eval_freq: 2000  # callback calls, i.e. steps of the vectorised env (all copies at once)
    n_eval_episodes: 4

# The paper's settings: 125 cycles on pistonball, PettingZoo's time limits elsewhere.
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
pursuit:
  env:
    max_cycles: 500
