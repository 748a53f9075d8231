# MAMBA hyperparameters: a `default` entry and one entry per task, merged over the default.
# `env` goes to sb3_clwpo.make_vec_env (copies, frame stack, image size, PettingZoo kwargs),
# `eval` to TeamEvalCallback, every other key to MAMBA(...). Unlisted keys keep MAMBA's defaults, which are the
# reference implementation's (jbr-ai-labs/mamba, configs/dreamer/*.py): 40 windows of 50 steps, one update per
# finished episode, horizon 15, 5 PPO epochs of minibatches of 2000, clip 0.2, entropy 1e-3 annealed by 0.99998,
# gamma 0.99, lambda 0.95, model learning rate 2e-4, actor and critic 5e-4, 32 x 32 discrete latents, KL balance 0.8.
# Frame stack 1: the world model's GRU carries the history (motion included) that MASAC and MAPPO stack frames for,
# as the reference's recurrent model does on its single observations.
default:
  policy: CnnPolicy
  buffer_size: 50000
  learning_starts: 5000
  env:
    n_envs: 4
    frame_stack: 1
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
