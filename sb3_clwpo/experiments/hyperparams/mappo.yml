# MAPPO hyperparameters: a `default` entry and one entry per task, merged over the default.
# `env` goes to sb3_clwpo.make_vec_env (copies, frame stack, image size, PettingZoo kwargs),
# `eval` to TeamEvalCallback, every other key to MAPPO(...). Unlisted keys keep MAPPO's defaults, which are the
# reference implementation's (marlbenchmark/on-policy, onpolicy/config.py) for a feed-forward policy: clip 0.2
# (ratio and value), entropy 0.01, value coefficient 1, Huber delta 10, gradient norm 10, gamma 0.99,
# GAE lambda 0.95, value normalisation on. Frame stacking stands in for the reference's recurrent policy.
default:
  policy: CnnPolicy
  n_steps: 200  # steps of each copy per rollout (the reference's episode_length)
  batch_size: null  # one minibatch of the whole rollout (the reference's num_mini_batch 1, the paper's advice)
  n_epochs: 15  # the reference's ppo_epoch
  learning_rate: 5.0e-4  # actor and value (the reference's lr and critic_lr)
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
